"""serial_bridge conventions against the simulated board (real rclpy).

Covariances from the noise parameters (integers accepted), /diagnostics through the shared
helper.
"""

from __future__ import annotations

import pytest
from balancebot_bridge.bridge_node import SerialBridgeNode
from balancebot_bridge.sim_board import SimBoard
from balancebot_bringup.testing import Probe, ros_context, spin_until
from balancebot_node_helpers.diagnostics import status_values
from balancebot_sim.scenario import load_scenario
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

pytestmark = pytest.mark.ros


def test_bridge_imu_covariances_and_diagnostics():
    board = SimBoard(load_scenario('case1'), release_after=10**9).start()
    try:
        with ros_context() as (ctx, ex):
            probe = Probe(ctx)
            imus = probe.listen(Imu, 'imu/data_raw')
            diags = probe.listen(DiagnosticArray, '/diagnostics')
            ex.add_node(probe.node)
            params = {'port': board.port, 'reset_wait_s': 0.3, 'diagnostics_period_s': 0.2,
                      'gyro_noise_std_radps': 0.002, 'accel_noise_std_mps2': 1}
            bridge = SerialBridgeNode(context=ctx, parameter_overrides=[
                Parameter(k, value=v) for k, v in params.items()])
            ex.add_node(bridge)
            name = 'serial_bridge: serial link'

            def latest():
                found = [st for a in diags for st in a.status if st.name == name]
                return found[-1] if found else None

            assert spin_until(ex, lambda: len(imus) >= 5 and latest() is not None, 15.0)
            m = imus[-1]
            assert list(m.angular_velocity_covariance) == pytest.approx(
                [4e-6, 0, 0, 0, 4e-6, 0, 0, 0, 4e-6])
            assert list(m.linear_acceleration_covariance) == [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
            assert spin_until(ex, lambda: int(status_values(latest())['sensor_frames']) >= 5,
                              5.0)
            status = latest()
            assert status.hardware_id == board.port
            values = status_values(status)
            assert values['connected'] == '1' and values['configured'] == '1'
    finally:
        board.stop()
