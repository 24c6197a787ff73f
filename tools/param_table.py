"""Print a node's parameters as a markdown table, from the node's own ParameterDescriptors.

    python tools/param_table.py balancebot_bridge.bridge_node:SerialBridgeNode
    python tools/param_table.py balancebot_tuner.tuner_node:TunerNode

Columns: parameter, type, default, range (rclpy range; '' when validated in the node's
on-set-parameters callback), read-only, description. The README's tables for serial_bridge and
the tuner are this output (the bridge is built with a placeholder ``port`` so that no board is
opened: its default, /dev/ttyACM0, is written in by hand); ``test/test_graph_parameters.py``
checks that every declared parameter of every node is named in README.md.
"""

from __future__ import annotations

import argparse
import importlib
import math
from typing import Any

#: Declared by rclpy itself on every node, not by balancebot.
RCLPY_OWN = {'use_sim_time', 'start_type_description_service'}

_TYPE_NAMES = {1: 'bool', 2: 'int', 3: 'double', 4: 'string', 5: 'byte[]', 6: 'bool[]',
               7: 'int[]', 8: 'double[]', 9: 'string[]'}


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return 'NaN' if math.isnan(value) else f'{value:g}'
    if isinstance(value, str):
        return repr(value) if value == '' else value
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return '[' + ', '.join(_fmt(v) for v in list(value)) + ']'
    return str(value).lower() if isinstance(value, bool) else str(value)


def _range(desc: Any) -> str:
    for rng in list(desc.floating_point_range) + list(desc.integer_range):
        return f'{_fmt(rng.from_value)} .. {_fmt(rng.to_value)}'
    return ''


def parameter_rows(node: Any) -> list[tuple[str, str, str, str, str, str]]:
    """(name, type, default, range, ro, description) of every parameter the node declared."""
    rows = []
    for name in sorted(n for n in node._parameters if n not in RCLPY_OWN):
        desc = node.describe_parameter(name)
        value = node.get_parameter(name).value
        text = ' '.join(desc.description.split()).replace('|', '\\|')
        default = _fmt(value).replace('|', '\\|')
        rows.append((name, _TYPE_NAMES.get(desc.type, str(desc.type)), default, _range(desc),
                     'ro' if desc.read_only else '', text))
    return rows


def make_node(factory: str, context: Any, overrides: dict[str, Any] | None = None) -> Any:
    """Instantiate ``module:Class`` in ``context`` with parameter overrides."""
    from rclpy.parameter import Parameter

    module, cls = factory.split(':')
    node_class = getattr(importlib.import_module(module), cls)
    params = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
    return node_class(context=context, parameter_overrides=params)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('factory', help='module:Class of the node')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='parameter override (string values)')
    args = parser.parse_args(argv)
    from balancebot_bringup.testing import ros_context

    overrides = dict(kv.split('=', 1) for kv in args.set)
    if args.factory.endswith('SerialBridgeNode'):
        overrides.setdefault('port', '/nonexistent/balancebot-tty')   # do not open a port
    with ros_context() as (ctx, executor):
        node = make_node(args.factory, ctx, overrides)
        executor.add_node(node)
        print('| parameter | type | default | range | ro | meaning |')
        print('|---|---|---|---|---|---|')
        for row in parameter_rows(node):
            print(f'| `{row[0]}` | ' + ' | '.join(row[1:]) + ' |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
