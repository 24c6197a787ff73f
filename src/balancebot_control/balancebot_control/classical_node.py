"""ROS 2 ``classical`` node: LQR / PID baseline publishing ``wheel_torque_cmd`` directly.

Subscribes ``imu/data`` (filtered pitch) and ``joint_states``, pairs them by stamp, runs the
tilt-corrected wheel odometry (:class:`balancebot_control.estimation.WheelOdometry`) and the
registry controller (:func:`balancebot_control.registry.make_controller`, the same core as the
episode runner), and publishes the command stamped with the sample it answers. It replaces the
branch + fusion nodes in the same graph.

Driving (issue #13, :mod:`balancebot_control.drive_ros`): it follows ``drive/reference`` by stamp
(``Reference(x_m=x_ref, x_dot_mps=v_ref, x_drive_m=x_ref - x_ref_m)``; stale after
``drive_timeout_s`` = 0.5 s: the last x_ref held with v_ref 0) and, as the fusion does for the
fuzzy controllers, puts the drive node's ``yaw_torque_cmd`` (the sample's, else the newest within
0.5 s, else 0) into ``wheel_torque_cmd`` torque.z within the headroom the total leaves
(:func:`balancebot_control.drive.limit_yaw_torque`, the scenario's torque limit). Without a drive
node (no ``drive/reference``, no ``yaw_torque_cmd``) the output is exactly as before.
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from balancebot_control.drive import limit_yaw_torque
from balancebot_control.drive_ros import DriveInputsMixin, DriveRosError, StampedValue, yaw_torque
from balancebot_control.estimation import WheelOdometry
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.registry import make_controller
from balancebot_control.ros_conversions import (
    PairedInputs,
    SampleInputsMixin,
    command_qos,
    controller_rng_for,
    descriptor,
    float_descriptor,
    grid_seconds,
    int_descriptor,
    load_node_scenario,
    make_wrench,
    run_node,
    stamp_key,
)

CLASSICAL = ('lqr', 'pid')


class ClassicalNode(NumericParametersMixin, SampleInputsMixin, DriveInputsMixin, Node):
    """LQR or PID on imu/data + joint_states -> wheel_torque_cmd (see module docstring)."""

    def __init__(self, node_name: str = 'classical', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('controller', 'lqr', descriptor(
            'Classical baseline: lqr or pid (balancebot_control registry).', read_only=True))
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or file giving the model constants (wheel radius, limits, x0).',
            read_only=True))
        self.declare_parameter('seed', -1, int_descriptor(
            'Episode seed of the controller generator, applied at start and by ~/reset; -1 keeps '
            'the scenario seed.', -1, 2**31 - 1))
        self.declare_parameter('sample_grid_s', 0.0, float_descriptor(
            'When > 0 stamps are sample times k*grid (simulated plant) and the observation time '
            'is the float k*grid the simulator used; 0 takes stamps as they are.', 0.0, 1.0,
            read_only=True))
        self.declare_parameter('x_ref_m', math.nan, descriptor(
            'Position set point, m; NaN uses the scenario value.'))
        self.declare_parameter('theta_ref_deg', math.nan, descriptor(
            'Tilt set point, deg; NaN uses the scenario value.'))
        name = str(self.get_parameter('controller').value)
        if name not in CLASSICAL:
            msg = f'classical parameter controller must be one of {CLASSICAL}, got {name!r}'
            raise ValueError(msg)
        self._scenario = load_node_scenario(str(self.get_parameter('scenario').value), -1)
        self.controller = make_controller(name, self._scenario)
        self.odometry = WheelOdometry(self._scenario.plant.wheel_radius_m,
                                      self._scenario.initial_state.x_m)
        self._ref = self._reference()
        self._grid = float(self.get_parameter('sample_grid_s').value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.reset_controller()
        self._pub = self.create_publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        self._pairs = PairedInputs(('imu', 'joints'), self._compute, self._pub.publish,
                                   self._warn, on_restart=self.reset_controller)
        self._imu_sub = self.create_subscription(Imu, 'imu/data', self._on_imu,
                                                 qos_profile_sensor_data)
        self._joint_sub = self.create_subscription(JointState, 'joint_states', self._on_joints,
                                                   qos_profile_sensor_data)
        self.init_drive()
        self._torque_limit = float(self._scenario.actuator.torque_limit_nm)
        self._yaw = StampedValue(float(self.get_parameter('drive_timeout_s').value))
        self._yaw_sub = self.create_subscription(WrenchStamped, 'yaw_torque_cmd',
                                                 self._on_yaw_torque, command_qos())
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)

    def _reference(self, x_ref: float | None = None, theta_ref_deg: float | None = None) -> Any:
        x = float(self.get_parameter('x_ref_m').value) if x_ref is None else x_ref
        th = float(self.get_parameter('theta_ref_deg').value) if theta_ref_deg is None \
            else theta_ref_deg
        x = self._scenario.x_ref_m if math.isnan(x) else x
        th = self._scenario.theta_ref_deg if math.isnan(th) else th
        return Reference(x_m=float(x), theta_rad=math.radians(float(th)))

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        for key in ('x_ref_m', 'theta_ref_deg'):
            if key in values:
                try:
                    v = float(values[key])
                except (TypeError, ValueError):
                    return SetParametersResult(successful=False,
                                               reason=f'{key} must be a number')
                if math.isinf(v) or (key == 'theta_ref_deg' and abs(v) > 30.0):
                    return SetParametersResult(
                        successful=False,
                        reason=f'{key} must be finite (theta_ref |deg| <= 30), got {v!r}')
        if 'x_ref_m' in values or 'theta_ref_deg' in values:
            self._ref = self._reference(
                float(values['x_ref_m']) if 'x_ref_m' in values else None,
                float(values['theta_ref_deg']) if 'theta_ref_deg' in values else None)
        return SetParametersResult(successful=True)

    def reset_controller(self) -> None:
        """Restore the controller state and the odometry origin (a new episode)."""
        self.controller.reset(controller_rng_for(self.episode_seed()))
        self.odometry.reset()
        if hasattr(self, '_yaw'):
            self._yaw.reset()
            self.drive_restart()

    def _on_yaw_torque(self, msg: WrenchStamped) -> None:
        try:
            value = yaw_torque(msg)
        except DriveRosError as exc:
            self._warn(f'{exc}: skipped')
            return
        key = stamp_key(msg.header)
        if self._yaw.newest_key is not None and key < self._yaw.newest_key:
            self._yaw.reset()              # the drive node restarted its episode
        self._yaw.offer(key, value)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        self.reset_controller()
        self._pairs.reset()
        response.success = True
        response.message = f'{self.controller.name} reset'
        return response

    def _compute_sample(self, key: int, parts: dict[str, Any],
                        drive: tuple[float, float] | None) -> WrenchStamped:
        """The command for one sample; ``drive`` = (x_ref, v_ref) or None (module doc)."""
        theta, theta_dot = parts['imu']
        angles, rates = parts['joints']
        x, x_dot = self.odometry.update(angles, rates, theta, theta_dot)
        obs = Observation(grid_seconds(key, self._grid), x, x_dot, theta, theta_dot)
        ref = self._ref
        if drive is not None:
            ref = Reference(x_m=drive[0], theta_rad=ref.theta_rad, x_dot_mps=drive[1],
                            x_drive_m=drive[0] - float(self._scenario.x_ref_m))
        u = float(self.controller.compute(obs, ref))
        if not math.isfinite(u):
            msg = f'{self.controller.name} returned a non-finite torque {u!r}'
            raise ValueError(msg)
        if self._yaw.newest_key is None:
            return make_wrench(key, u)
        dtau = limit_yaw_torque(u, self._yaw.value(key), self._torque_limit)
        return make_wrench(key, u, torque_z=dtau)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control classical``."""
    run_node(ClassicalNode, args)


if __name__ == '__main__':
    main()
