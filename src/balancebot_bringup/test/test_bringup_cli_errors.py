"""Every bringup CLI error is ONE line on stderr (``<prog>: error: ...``) and exit code 2.

Bad arguments are caught before anything starts (no graph, no board, no ROS traffic), so these
tests run the ``main(argv)`` of each CLI in-process; one case goes through a subprocess to see
that no traceback reaches the terminal.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from balancebot_bringup import demo, hil, report, runners, tune_service
from balancebot_node_helpers import cli

CASES = [
    (runners.main, 'run_graph', ['--source', 'serial', '--mode', 'lockstep'], 'real time only'),
    (runners.main, 'run_graph', ['--controller', 'nope'], "invalid choice: 'nope'"),
    (runners.main, 'run_graph', ['--seed', '-5'], 'seed must be an integer >= -1, got -5'),
    (runners.main, 'run_graph', ['--bogus'], 'unrecognized arguments: --bogus'),
    (demo.main, 'demo', ['--scenarios', 'case1', 'nope'], "scenario 'nope'"),
    (demo.main, 'demo', ['--timeout', '0'], '--timeout must be > 0 s, got 0.0'),
    (demo.main, 'demo', ['--seed', 'x'], "invalid int value: 'x'"),
    (report.main, 'report', [], 'give bags or --core SCENARIO'),
    (report.main, 'report', ['/nonexistent/bag_dir'], "bag '/nonexistent/bag_dir'"),
    (report.main, 'report', ['--core', 'nope'], "scenario 'nope'"),
    (report.main, 'report', ['--core', 'case1', '--controller', 'nope'],
     "unknown controller 'nope'"),
    (hil.main, 'hil', ['--scenario', 'nope'], "scenario 'nope'"),
    (hil.main, 'hil', ['--flip', '2'], 'bit_flip_per_byte must be a probability in [0, 1]'),
    (hil.main, 'hil', ['--controller', 'nope'], "got 'nope'"),
    (hil.main, 'hil', ['--timeout', '-1'], '--timeout must be > 0 s, got -1.0'),
    (hil.main, 'hil', ['--mode', 'fast'], "invalid choice: 'fast'"),
    (tune_service.main, 'tune_service', ['--population', '0'], 'population must be'),
    (tune_service.main, 'tune_service', ['--seeds', '-1'], 'got -1'),
    (tune_service.main, 'tune_service', ['--scenario', 'nope'], "scenario 'nope'"),
    (tune_service.main, 'tune_service', ['--set', 'eta=1'], '--set and --cancel need --attach'),
    (tune_service.main, 'tune_service', ['--attach', '--set', 'novalue'],
     "expected NAME=VALUE, got 'novalue'"),
]


def _run(main, argv):
    try:
        return main(argv)
    except SystemExit as exc:   # argparse errors exit through the parser
        return exc.code


@pytest.mark.parametrize('case', CASES, ids=[f'{c[1]}:{" ".join(c[2]) or "-"}' for c in CASES])
def test_cli_error_is_one_line_and_exit_code_2(case, capsys, tmp_path, monkeypatch):
    main, prog, argv, expected = case
    monkeypatch.chdir(tmp_path)   # report/demo default --out folders land here, not in the repo
    code = _run(main, argv)
    out, err = capsys.readouterr()
    assert code == cli.EXIT_USAGE, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f'{prog}: error: '), err
    assert expected in lines[0]
    assert 'Traceback' not in err + out


def test_run_graph_serial_without_mode_runs_in_real_time():
    """``run_graph --source serial`` without ``--mode`` no longer inherits lockstep."""
    assert runners.cli_mode(None, 'serial') == 'realtime'
    assert runners.cli_mode(None, 'sim') is None            # bringup.yaml's default
    assert runners.cli_mode('lockstep', 'serial') == 'lockstep'   # rejected by the check
    config = runners.config_from_settings(source='serial', mode=runners.cli_mode(None, 'serial'))
    assert config.mode == 'realtime'


def test_no_traceback_reaches_the_terminal():
    result = subprocess.run(
        [sys.executable, '-m', 'balancebot_bringup.runners', '--source', 'serial', '--mode',
         'lockstep'], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'run_graph: error: graph source serial runs in real time only (mode realtime), '
        'got lockstep']


def test_helper_keeps_the_traceback_of_an_unexpected_error():
    """Only the listed error classes become one line: a bug still raises."""
    def body() -> int:
        raise KeyError('bug')

    with pytest.raises(KeyError):
        cli.run_cli('x', body, (ValueError,))


def test_helper_collapses_a_multi_line_message(capsys):
    def body() -> int:
        raise cli.CliError('first line\n  second line')

    assert cli.run_cli('x', body) == cli.EXIT_USAGE
    assert capsys.readouterr().err == 'x: error: first line second line\n'
