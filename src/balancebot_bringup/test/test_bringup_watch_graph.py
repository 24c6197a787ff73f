"""The watching nodes in the graph: off by default, added by describe/live_view, passive.

``describe`` adds description_publisher + odometry, ``live_view`` also the live_view node; the
launch arguments parse to the same settings; a lockstep episode with all of them gives the very
same commands as without them, and the estimated x differs from the plant's true x by exactly
r times the tilt-estimate error plus less than one encoder count.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from balancebot_bringup.graph import (
    GraphConfig,
    GraphError,
    build_graph,
    config_from_launch_values,
)
from balancebot_bringup.runners import EpisodeMonitor, OneProcessRunner
from balancebot_bringup.testing import Probe, ros_context, spin_until, stamp_ns
from balancebot_control.ros_conversions import command_qos
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

WATCH = ('description_publisher', 'odometry', 'live_view')


def _names(config):
    return [s.name for s in build_graph(config)]


@pytest.mark.parametrize('controller', ['mjaya-dflc', 'lqr'])
def test_default_graph_has_no_watching_nodes(controller):
    names = _names(GraphConfig(controller=controller))
    assert not set(WATCH) & set(names)


def test_describe_and_live_view_add_their_nodes():
    names = _names(GraphConfig(controller='lqr', describe=True))
    assert names[-2:] == ['description_publisher', 'odometry']
    specs = {s.name: s for s in build_graph(GraphConfig(controller='lqr', scenario='case2',
                                                        live_view=True, live_view_port=0))}
    assert set(WATCH) <= set(specs)
    assert specs['odometry'].parameters['scenario'] == 'case2'
    assert specs['odometry'].parameters['yaw_mode'] == 'planar'        # control.yaml
    assert specs['live_view'].parameters == {'port': 0}
    assert specs['live_view'].package == 'balancebot_bringup'
    for name in WATCH:
        assert specs[name].node_class().__name__ in specs[name].factory
    # Replay: the odometry runs on the replayed clock like the controllers.
    replay = {s.name: s for s in build_graph(GraphConfig(source='none', describe=True))}
    assert replay['odometry'].parameters['use_sim_time'] is True
    override = GraphConfig(live_view=True, overrides={'live_view': {'host': '127.0.0.1',
                                                                    'port': 9000}})
    assert {s.name: s for s in build_graph(override)}['live_view'].parameters['port'] == 9000


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'live_view_port': 70000}, 'live_view_port'),
    ({'live_view_port': True}, 'live_view_port'),
    ({'describe': 'yes'}, 'describe'),
])
def test_watch_settings_are_checked(kwargs, match):
    with pytest.raises(GraphError, match=match):
        GraphConfig(**kwargs).check()


def test_launch_values_parse_the_watch_arguments():
    config = config_from_launch_values({'describe': 'true', 'live_view': 'false',
                                        'live_view_port': '8800'})
    assert (config.describe, config.live_view, config.live_view_port) == (True, False, 8800)
    assert config_from_launch_values({'live_view': 'ON'}).live_view is True
    default = config_from_launch_values({'describe': '', 'live_view': ''})
    assert (default.describe, default.live_view) == (False, False)
    with pytest.raises(GraphError, match="describe must be true or false, got 'maybe'"):
        config_from_launch_values({'describe': 'maybe'})
    with pytest.raises(GraphError, match='live_view_port must be an integer'):
        config_from_launch_values({'live_view_port': 'http'})


def test_demo_live_view_arguments():
    from balancebot_bringup import demo

    assert demo.main(['--live-view', '--live-view-port', '70000', '--scenarios', 'case1']) == 2


def _episode(config):
    """One one-process lockstep episode: (stamp, torque) commands, odom, true x per stamp."""
    from balancebot_sim.plant_node import TRUTH_QOS, odometry_state

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        cmds = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        odom = probe.listen(Odometry, 'odom', command_qos())
        truth = probe.listen(Odometry, 'plant/ground_truth', TRUTH_QOS)
        ex.add_node(probe.node)
        monitor = EpisodeMonitor(ctx)
        ex.add_node(monitor.node)
        runner = OneProcessRunner(build_graph(config))
        runner.start(ctx, ex)
        try:
            assert spin_until(ex, monitor.finished, 300.0), monitor.status
            spin_until(ex, lambda: False, 0.5)
        finally:
            runner.stop()
        return ([(stamp_ns(m.header), m.wrench.torque.y) for m in cmds],
                {stamp_ns(m.header): m for m in odom},
                {stamp_ns(m.header): odometry_state(m) for m in truth},
                monitor.status)


@pytest.mark.slow
def test_watching_leaves_the_lockstep_episode_unchanged_and_odom_follows_the_truth():
    base = GraphConfig(controller='lqr', mode='lockstep', duration_s=2.0)
    plain_cmds, plain_odom, _, plain_status = _episode(base)
    cmds, odom, truth, status = _episode(dataclasses.replace(base, live_view=True,
                                                             live_view_port=0))
    assert plain_odom == {}
    assert plain_status['state'] == status['state'] == 'finished'
    assert cmds == plain_cmds                 # bit for bit: the watchers only listen
    assert set(odom) == set(truth)            # one estimate per sample
    assert len(cmds) == len(truth) == 201     # samples 0 .. 200 of the 2 s episode
    # Estimated vs true x: x_est = r (phi_rel + theta_est) with phi_rel = x / r - theta rounded
    # down to an encoder count (floor), so x_est - x = r (theta_est - theta) - r (0 .. 1 count).
    r, count = 0.04, 2.0 * math.pi / 2200
    for k, (x, _, theta, _) in truth.items():
        o = odom[k].pose.pose.orientation
        theta_est = 2.0 * math.atan2(o.y, o.w)
        residual = odom[k].pose.pose.position.x - x - r * (theta_est - theta)
        assert -r * count - 1e-12 <= residual <= 1e-12, (k, residual)
