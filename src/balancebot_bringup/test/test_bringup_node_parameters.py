"""Parameter conventions of the nodes (real rclpy): integers for doubles, frozen rates."""

from __future__ import annotations

import math

import pytest
from balancebot_bringup.testing import Probe, ros_context
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


def _node(ctx, factory, **overrides):
    module, cls = factory.split(':')
    node_class = getattr(__import__(module, fromlist=[cls]), cls)
    return node_class(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                        for k, v in overrides.items()])


# node factory, a double parameter, an integer in its range
NODES = [
    ('balancebot_sim.plant_node:PlantNode', 'duration_s', 1, {'autostart': False}),
    ('balancebot_control.imu_filter_node:ImuFilterNode', 'q_angle', 1, {}),
    ('balancebot_control.branch_node:BranchNode', 'eta_w', 0, {}),
    ('balancebot_control.fusion_node:FusionNode', 'alpha', 1, {}),
    ('balancebot_control.classical_node:ClassicalNode', 'x_ref_m', 0, {}),
    ('balancebot_tuner.tuner_node:TunerNode', 'weights.q_theta', 2, {}),
]


@pytest.mark.parametrize(('factory', 'name', 'value', 'extra'), NODES,
                         ids=[n[0].split(':')[1] for n in NODES])
def test_integers_are_accepted_for_double_parameters(factory, name, value, extra):
    with ros_context() as (ctx, ex):
        # At start-up (params file / -p name:=0 give an integer) ...
        node = _node(ctx, factory, **extra, **{name: value})
        ex.add_node(node)
        got = node.get_parameter(name)
        assert got.type_ == Parameter.Type.DOUBLE and got.value == float(value)
        # ... and live: node.set_parameters and the set_parameters service.
        assert node.set_parameters([Parameter(name, value=value)])[0].successful
        assert node.get_parameter(name).type_ == Parameter.Type.DOUBLE
        # Other types are still refused, with rclpy's reason.
        bad = node.set_parameters([Parameter(name, value='zero')])[0]
        assert not bad.successful and 'type' in bad.reason.lower()


def test_ros2_param_set_integer_zero_freezes_eta_w():
    """``ros2 param set /tilt_dflc eta_w 0`` (an INTEGER ParameterValue over the service)."""
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, ex):
        node = BranchNode('tilt_dflc', branch='tilt', context=ctx)
        probe = Probe(ctx)
        ex.add_node(node)
        ex.add_node(probe.node)
        request = SetParameters.Request(parameters=[ParameterMsg(
            name='eta_w', value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                               integer_value=0))])
        result = probe.call(ex, SetParameters, '/tilt_dflc/set_parameters', request)
        assert result.results[0].successful, result.results[0].reason
        assert node.get_parameter('eta_w').value == 0.0
        assert node.core.eta['eta_w'] == 0.0
        # A negative integer is converted too, then refused by the declared range.
        request.parameters[0].value.integer_value = -1
        result = probe.call(ex, SetParameters, '/tilt_dflc/set_parameters', request)
        assert not result.results[0].successful


def test_an_integer_nan_default_parameter_takes_an_integer_set_point():
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, _ex):
        node = BranchNode('wheel_dflc', branch='wheel', context=ctx,
                          parameter_overrides=[Parameter('reference', value=1)])
        assert node.get_parameter('reference').value == 1.0
        assert node.reference() == 1.0
        assert math.isnan(BranchNode('tilt_dflc', branch='tilt', context=ctx)
                          .get_parameter('reference').value)


def test_rates_the_position_loop_holds_at_zero_are_read_only_zero():
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, _ex):
        wheel = BranchNode('wheel_dflc', branch='wheel', context=ctx,
                           parameter_overrides=[Parameter('eta_c', value=0.01)])
        assert wheel.frozen_eta == ('eta_c', 'eta_sigma')
        for key in ('eta_c', 'eta_sigma'):
            assert wheel.get_parameter(key).value == 0.0     # the override is not in effect
            assert wheel.describe_parameter(key).read_only
            result = wheel.set_parameters([Parameter(key, value=0.01)])[0]
            assert not result.successful and 'read-only' in result.reason
            assert wheel.core.eta[key] == 0.0
        assert wheel.set_parameters([Parameter('eta_w', value=0.001)])[0].successful
        tilt = BranchNode('tilt_dflc', branch='tilt', context=ctx)
        assert tilt.frozen_eta == ()
        assert not tilt.describe_parameter('eta_c').read_only
