"""Every parameter of every balancebot node is documented: a description, a range for numbers.

The style guide's rule (py_trees_ros): each parameter carries a full ``ParameterDescriptor``.
Numeric parameters carry an rclpy range, except set points whose default is NaN ("use the
scenario value"): a range would reject NaN, so their nodes validate them in the
on-set-parameters callback instead (listed here, each tested with the node).
"""

from __future__ import annotations

import math

import pytest
from balancebot_bringup.testing import ros_context

#: (module:Class, constructor kwargs)
NODES = [
    ('balancebot_sim.plant_node:PlantNode', {}),
    ('balancebot_control.imu_filter_node:ImuFilterNode', {}),
    ('balancebot_control.branch_node:BranchNode', {'branch': 'tilt'}),
    ('balancebot_control.branch_node:BranchNode', {'branch': 'wheel'}),
    ('balancebot_control.fusion_node:FusionNode', {}),
    ('balancebot_control.classical_node:ClassicalNode', {}),
    ('balancebot_control.wheel_estimator_node:WheelEstimatorNode', {}),
    ('balancebot_control.odometry_node:OdometryNode', {}),
    ('balancebot_control.drive_node:DriveNode', {}),
    ('balancebot_bringup.teleop_keyboard_node:TeleopKeyboard', {}),
    ('balancebot_description.description_node:DescriptionPublisher', {}),
    ('balancebot_bringup.live_view_node:LiveViewNode', {}),
    ('balancebot_tuner.tuner_node:TunerNode', {}),
    ('balancebot_bridge.bridge_node:SerialBridgeNode', {'port': '/nonexistent/balancebot-tty'}),
]
#: NaN-default set points validated in the nodes' callbacks instead of an rclpy range.
NAN_SET_POINTS = {'initial_tilt_deg', 'reference', 'theta_ref_deg', 'x_ref_m'}


def _make(factory: str, kwargs: dict, context):
    import importlib

    from rclpy.parameter import Parameter

    module, cls = factory.split(':')
    node_class = getattr(importlib.import_module(module), cls)
    if 'port' in kwargs:
        return node_class(context=context,
                          parameter_overrides=[Parameter('port', value=kwargs['port'])])
    return node_class(context=context, **kwargs)


@pytest.mark.parametrize(('factory', 'kwargs'), NODES,
                         ids=[f'{f.split(":")[1]}-{k.get("branch", "")}' for f, k in NODES])
def test_every_parameter_has_a_description_and_numbers_a_range(factory, kwargs):
    with ros_context() as (ctx, executor):
        node = _make(factory, kwargs, ctx)
        executor.add_node(node)
        names = sorted(n for n in node._parameters if n != 'use_sim_time')
        assert names
        problems = []
        for name in names:
            desc = node.describe_parameter(name)
            value = node.get_parameter(name).value
            if not desc.description.strip():
                problems.append(f'{name}: no description')
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            ranged = bool(desc.floating_point_range or desc.integer_range)
            if numeric and not ranged:
                nan_set_point = name in NAN_SET_POINTS and math.isnan(float(value))
                if not nan_set_point:
                    problems.append(f'{name} = {value!r}: no range')
        assert problems == [], f'{node.get_name()}: {problems}'


@pytest.mark.parametrize(('factory', 'kwargs'), NODES,
                         ids=[f'{f.split(":")[1]}-{k.get("branch", "")}' for f, k in NODES])
def test_every_parameter_is_named_in_the_readme(factory, kwargs):
    """The README's parameter tables name every parameter the node declares (`name`)."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / 'README.md').read_text(encoding='utf-8')
    with ros_context() as (ctx, executor):
        node = _make(factory, kwargs, ctx)
        executor.add_node(node)
        declared = sorted(n for n in node._parameters
                          if n not in ('use_sim_time', 'start_type_description_service'))
    missing = [n for n in declared if f'`{n}`' not in readme]
    assert missing == [], f'{factory}: not in README.md: {missing}'


@pytest.mark.parametrize('factory', ['balancebot_tuner.tuner_node:TunerNode',
                                     'balancebot_bridge.bridge_node:SerialBridgeNode'])
def test_generated_readme_tables_are_current(factory):
    """The tuner and bridge tables in README.md are tools/param_table.py's output, row by row."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location('param_table', root / 'tools' / 'param_table.py')
    param_table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(param_table)
    readme = (root / 'README.md').read_text(encoding='utf-8')
    overrides = {'port': '/nonexistent/balancebot-tty'} if 'Bridge' in factory else {}
    with ros_context() as (ctx, executor):
        node = param_table.make_node(factory, ctx, overrides)
        executor.add_node(node)
        rows = param_table.parameter_rows(node)
    stale = [f'| `{r[0]}` | ' + ' | '.join(r[1:]) + ' |' for r in rows if r[0] != 'port']
    stale = [line for line in stale if line not in readme]
    assert stale == [], f'regenerate with tools/param_table.py {factory}: {stale}'
