"""Shared helpers of the evaluate / compare / tune command-line tools (argparse, JSON, errors).

* :func:`add_scenario_arguments` / :func:`add_output_arguments`: the common options
  (``--scenario``, ``--seeds``, ``--seed-start``, ``--option KEY=VALUE``, ``--json``).
* :func:`parse_options`: ``KEY=VALUE`` pairs -> dict, values parsed as YAML scalars/lists
  (``q=[100,4,365,1]``, ``saturate=false``, ``kp_theta=16``).
* :func:`load_scenario_arg`: a built-in name or a YAML path, with a clear error.
* :func:`to_jsonable` / :func:`dump_json`: numpy and non-finite values -> plain JSON (NaN/inf ->
  null, so the output is strict JSON).
* :func:`run_main`: runs a ``main(argv) -> int`` body, turning the project's error classes into
  ``<prog>: error: <message>`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

EXIT_USAGE = 2


class CliError(ValueError):
    """A command-line argument is invalid; the message names it."""


def add_scenario_arguments(parser: argparse.ArgumentParser, *, multiple: bool = False) -> None:
    """Add ``--scenario`` (one, or several with ``multiple``), ``--seeds``, ``--seed-start``."""
    if multiple:
        parser.add_argument('--scenario', '--scenarios', dest='scenarios', nargs='+',
                            default=['case1'], metavar='NAME|PATH',
                            help='built-in scenario names or YAML files (default: case1)')
    else:
        parser.add_argument('--scenario', default='case1', metavar='NAME|PATH',
                            help='built-in scenario (case1, case2, case1-encoderless, drive, '
                                 'experiment) or a YAML file')
    parser.add_argument('--seeds', type=int, default=20, metavar='N',
                        help='number of noise seeds (default: 20)')
    parser.add_argument('--seed-start', type=int, default=None, metavar='S',
                        help="first seed (default: the scenario's seed); seeds S .. S+N-1")
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='KEY=VALUE',
                        help='scenario override, dotted key (e.g. actuator.torque_limit_nm=1.5)')


def add_controller_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--controller`` and repeated ``--option KEY=VALUE`` (controller factory options)."""
    parser.add_argument('--controller', required=True, metavar='NAME',
                        help='registered controller name (see balancebot_control.registry)')
    parser.add_argument('--option', dest='options', action='append', default=[],
                        metavar='KEY=VALUE', help='controller option (repeatable)')


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--json`` (one JSON object on stdout instead of the table)."""
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object instead of a table')


def parse_options(pairs: Sequence[str], what: str = 'option') -> dict[str, Any]:
    """``['k=v', ...]`` -> ``{k: yaml(v)}``; a pair without ``=`` raises :class:`CliError`."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition('=')
        key = key.strip()
        if not sep or not key:
            msg = f'{what} {pair!r} must look like KEY=VALUE'
            raise CliError(msg)
        try:
            out[key] = yaml.safe_load(value) if value.strip() else ''
        except yaml.YAMLError:
            out[key] = value
    return out


def seed_list(seeds: int, seed_start: int | None, scenario_seed: int) -> list[int]:
    """Seeds ``start .. start + seeds - 1`` (``start`` defaults to the scenario's seed)."""
    if isinstance(seeds, bool) or seeds < 1:
        msg = f'--seeds must be >= 1, got {seeds!r}'
        raise CliError(msg)
    start = scenario_seed if seed_start is None else seed_start
    if start < 0:
        msg = f'--seed-start must be >= 0, got {start!r}'
        raise CliError(msg)
    return list(range(start, start + seeds))


def load_scenario_arg(name_or_path: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """Load a built-in scenario or a YAML file (ScenarioError with the name/path on failure)."""
    from balancebot_sim.scenario import ScenarioError, load_scenario, scenario_names

    looks_like_path = name_or_path.endswith(('.yaml', '.yml')) or '/' in name_or_path
    is_file = Path(name_or_path).is_file()
    if looks_like_path and not is_file:
        msg = f'scenario file {name_or_path!r} does not exist'
        raise ScenarioError(msg)
    if not is_file and name_or_path not in scenario_names():
        msg = (f'unknown scenario {name_or_path!r}; built-ins: {", ".join(scenario_names())} '
               '(or give a path to a .yaml file)')
        raise ScenarioError(msg)
    return load_scenario(name_or_path, dict(overrides) if overrides else None)


def build_controller(name: str, scenario: Any, options: Mapping[str, Any] | None = None) -> Any:
    """Check that controller ``name`` can be built for ``scenario`` with ``options``.

    Returns the controller; unknown names, registered-but-missing modules and rejected options
    become :class:`CliError` / ``ControllerError`` with a message naming them.
    """
    from balancebot_control.registry import controller_names, make_controller

    if name not in controller_names():
        msg = f'unknown controller {name!r}; choose one of {", ".join(controller_names())}'
        raise CliError(msg)
    try:
        return make_controller(name, scenario, **dict(options or {}))
    except (ModuleNotFoundError, AttributeError) as exc:
        msg = f'controller {name!r} is registered but not available in this checkout ({exc})'
        raise CliError(msg) from None
    except TypeError as exc:
        msg = f'controller {name!r} rejected the options {sorted(options or {})}: {exc}'
        raise CliError(msg) from None


def to_jsonable(obj: Any) -> Any:
    """Recursively convert numpy types, tuples and non-finite floats (-> None) for json."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    return obj


def dump_json(obj: Any) -> str:
    """Strict JSON text (no NaN/Infinity) of ``obj``."""
    return json.dumps(to_jsonable(obj), allow_nan=False)


def format_value(value: Any, digits: int = 4) -> str:
    """Human-readable number (``-`` for None)."""
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def format_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Left-aligned first column, right-aligned others, columns padded to fit."""
    cells = [list(header)] + [[format_value(v) for v in row] for row in rows]
    widths = [max(len(str(r[i])) for r in cells) for i in range(len(header))]
    lines = []
    for j, row in enumerate(cells):
        parts = [str(row[0]).ljust(widths[0])]
        parts += [str(v).rjust(w) for v, w in zip(row[1:], widths[1:], strict=True)]
        lines.append('  '.join(parts))
        if j == 0:
            lines.append('  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def user_errors() -> tuple[type[BaseException], ...]:
    """Exception classes reported as ``error: message`` (exit 2) instead of a traceback."""
    from balancebot_control.drive import DriveError
    from balancebot_control.estimation import EstimationError
    from balancebot_control.interfaces import ControllerError
    from balancebot_sim.scenario import ScenarioError

    errors: list[type[BaseException]] = [CliError, ControllerError, ScenarioError,
                                         EstimationError, DriveError, OSError]
    try:
        from balancebot_tuner.episode import EpisodeError
        from balancebot_tuner.executors import ExecutorError
        from balancebot_tuner.metrics import MetricsError
        errors += [EpisodeError, ExecutorError, MetricsError]
    except ImportError:  # pragma: no cover - only if the runner itself is broken
        pass
    return tuple(errors)


def check_controllers(names: Sequence[str]) -> None:
    """Raise :class:`CliError` naming the registry controllers if any of ``names`` is unknown."""
    from balancebot_control.registry import controller_names

    unknown = [c for c in names if c not in controller_names()]
    if unknown:
        msg = f'unknown controller(s) {unknown}; choose from {", ".join(controller_names())}'
        raise CliError(msg)


def print_result(result: Any, report: Path, as_json: bool) -> None:
    """Print ``result`` as JSON (``--json``) or the markdown ``report`` a CLI just wrote."""
    if as_json:
        print(dump_json(result))
    else:
        print(report.read_text(encoding='utf-8'))


def run_main(prog: str, body: Callable[[], int]) -> int:
    """Run ``body``; report user errors as ``prog: error: message`` on stderr, exit code 2."""
    try:
        return body()
    except user_errors() as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except ModuleNotFoundError as exc:
        print(f'{prog}: error: a required module is not available: {exc}', file=sys.stderr)
        return EXIT_USAGE
