"""Lockstep graph without encoders (plant + imu_filter + wheel_estimator + controller) == core."""

from __future__ import annotations

import numpy as np
import pytest
from balancebot_bringup.graph import GraphConfig, build_graph
from balancebot_bringup.recorder import read_bag
from balancebot_bringup.report import trajectory_from_bag
from balancebot_bringup.runners import run_graph

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('controller', ['lqr', 'dflc'])
def test_encoderless_graph_reproduces_the_core_runner(tmp_path, controller):
    from balancebot_tuner.episode import run_episode

    scenario = tmp_path / 'noenc.yaml'
    scenario.write_text('base: case1\nsensors: {encoders: false}\n', encoding='utf-8')
    config = GraphConfig(controller=controller, scenario=str(scenario), seed=2, duration_s=1.5)
    # The bringup adds the estimator by itself for a scenario without encoders.
    names = [spec.name for spec in build_graph(config)]
    assert names.count('wheel_estimator') == 1
    bag = tmp_path / 'bag'
    result = run_graph(config, runner='one', bag=bag, timeout_s=120.0)
    assert result['status']['state'] == 'finished'
    # Only the estimator publishes joint_states (the plant has no encoders).
    msgs = read_bag(bag)
    joints = msgs.get('/joint_states', [])
    assert len(joints) >= 150
    traj = trajectory_from_bag(bag)
    assert not traj.scenario.sensors.encoders
    core = run_episode(traj.scenario, controller, seed=2)
    assert len(traj) == len(core) == 150
    # Bit for bit: the estimate crosses the graph as virtual encoder readings that the core's
    # estimator reads back through the same odometry (wheel_estimator.wheel_readings).
    np.testing.assert_array_equal(traj.torque_cmd_nm, core.torque_cmd_nm)
    np.testing.assert_array_equal(traj.state, core.state)
    np.testing.assert_array_equal(traj.estimate, core.estimate)
    assert np.abs(core.estimate[:, 1]).max() > 1e-3      # x_dot estimate moved
