"""ROS 2 ``fusion`` node: ``u_theta`` + ``u_x`` -> ``wheel_torque_cmd`` (eq 4, safety cutoffs).

Pairs the two branch outputs and the filtered tilt (``imu/data``) by stamp and runs
:class:`balancebot_control.fusion.TorqueFusion` (the same core as the two-branch controller):
``u = sat(alpha u_theta + (1 - alpha) u_x)``, latched zero torque once ``|theta|`` exceeds the fall
cutoff. Stale-input cutoff: when a sample's inputs stay incomplete for ``stale_timeout_s`` (wall
clock), zero torque is published for it (a branch died or lags); ``~/reset`` clears the latch.
``/diagnostics`` (1 s, and at once when the latch trips): ERROR while the fall latch holds, WARN
when stale-input cutoffs or skipped non-finite inputs happened in the last period, else OK; values
= fall latch, counts of commands, cutoffs and skipped inputs, the last command's stamp.

Yaw (issue #13): ``yaw_torque_cmd`` (geometry_msgs/WrenchStamped, reliable, torque.z = yaw torque
``tau_R - tau_L`` N*m from the drive node, stamped with the sample it answers). By default it is
NOT paired: the command for sample k uses the newest yaw torque stamped at or before k that is
younger than ``yaw_max_age_s`` in stamp (sample) time, else 0 (``fusion.NewestYawTorque``; stamp
time, not arrival time, so lockstep runs need no wall clock, and a drive node that stops answering
goes stale after 0.5 s of samples in both modes). Unpaired, the yaw torque of sample k can miss
the command of sample k by one sample when the drive node answers after the branches (a race; the
total is unaffected). ``yaw_paired: true`` makes ``yaw_torque_cmd`` a fourth paired input instead
(deterministic lockstep runs with a drive node; a missing one then trips the stale-input cutoff).
Either way it is clamped to the headroom the fused total leaves (``drive.limit_yaw_torque`` with
``torque_limit_nm``: no wheel beyond half the limit) and sent in torque.z of ``wheel_torque_cmd``;
0 when fallen and in the stale-input cutoff. Without a drive node torque.z is 0 and everything
is as before. A non-finite torque.z is skipped (throttled warning, counted in ``skipped_inputs``
and ``skipped_yaw_inputs``).
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from balancebot_control.fusion import YAW_MAX_AGE_S, FusionError, NewestYawTorque, TorqueFusion
from balancebot_control.learning import ALPHA
from balancebot_control.ros_conversions import (
    PairedInputs,
    command_qos,
    descriptor,
    float_descriptor,
    imu_pitch,
    load_node_scenario,
    make_wrench,
    run_node,
    stamp_key,
    steady_clock,
    wrench_torque,
    wrench_yaw_torque,
)
from balancebot_node_helpers import diagnostics


class FusionNode(NumericParametersMixin, Node):
    """Eq 4 fusion with saturation, fall and stale-input cutoffs (see module docstring)."""

    def __init__(self, node_name: str = 'fusion', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or file: default torque limit and fall cutoff.', read_only=True))
        scenario = load_node_scenario(str(self.get_parameter('scenario').value), -1)
        self.declare_parameter('alpha', ALPHA, float_descriptor(
            'Fusion coefficient of eq 4 (share of the tilt branch).', 0.0, 1.0))
        self.declare_parameter('torque_limit_nm', float(scenario.actuator.torque_limit_nm),
                               float_descriptor('Saturation of the fused command, N*m.',
                                                1e-6, 100.0))
        self.declare_parameter('fall_cutoff_deg', float(scenario.fall_limit_deg),
                               float_descriptor('|theta| beyond which the torque is cut to zero '
                                                '(latched until ~/reset), deg.', 0.1, 180.0))
        self.declare_parameter('stale_timeout_s', 0.1, float_descriptor(
            'Publish zero torque for a sample whose inputs stay incomplete this long (wall '
            'clock), s.', 0.001, 600.0))
        self.declare_parameter('yaw_max_age_s', YAW_MAX_AGE_S, float_descriptor(
            'A yaw_torque_cmd older than this (stamp time, against the sample stamp) is stale: '
            'torque.z 0 until a fresh one arrives, s.', 0.001, 60.0))
        self.declare_parameter('yaw_paired', False, descriptor(
            'Pair yaw_torque_cmd by stamp like u_theta/u_x (deterministic lockstep with a drive '
            'node); false: the newest fresh one, 0 without a drive node.', read_only=True))
        self.yaw = NewestYawTorque(float(self.get_parameter('yaw_max_age_s').value))
        self.yaw_paired = bool(self.get_parameter('yaw_paired').value)
        self.core = TorqueFusion(float(self.get_parameter('alpha').value),
                                 float(self.get_parameter('torque_limit_nm').value),
                                 math.radians(float(self.get_parameter('fall_cutoff_deg').value)))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.stale_cutoffs = 0
        self.skipped_inputs = 0
        self.commands = 0
        self.yaw_commands = 0
        self.skipped_yaw_inputs = 0
        self._reported = (0, 0)
        self._pub = self.create_publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        slots = ('u_theta', 'u_x', 'imu') + (('yaw',) if self.yaw_paired else ())
        self._pairs = PairedInputs(slots, self._compute, self._publish,
                                   self._warn, on_restart=self._restart)
        qos = command_qos()
        self._subs = [
            self.create_subscription(WrenchStamped, 'u_theta',
                                     lambda m: self._on_u('u_theta', m), qos),
            self.create_subscription(WrenchStamped, 'u_x', lambda m: self._on_u('u_x', m), qos),
            self.create_subscription(Imu, 'imu/data', self._on_imu, qos_profile_sensor_data),
            self.create_subscription(WrenchStamped, 'yaw_torque_cmd', self._on_yaw, qos),
        ]
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)
        period = min(0.05, 0.5 * float(self.get_parameter('stale_timeout_s').value))
        self._timer = self.create_timer(period, self._on_stale_check, clock=steady_clock())
        self.diagnostics = diagnostics.Diagnostics(self, 'torque fusion',
                                                   update=self.diagnostic_status)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        if 'yaw_max_age_s' in values:
            try:
                NewestYawTorque(float(values['yaw_max_age_s']))
            except (FusionError, TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            probe = TorqueFusion(
                float(values.get('alpha', self.core.alpha)),
                float(values.get('torque_limit_nm', self.core.torque_limit_nm)),
                math.radians(float(values.get('fall_cutoff_deg',
                                              math.degrees(self.core.fall_cutoff_rad)))))
        except (FusionError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.core.set_alpha(probe.alpha)
        self.core.set_torque_limit(probe.torque_limit_nm)
        self.core.set_fall_cutoff(probe.fall_cutoff_rad)
        if 'yaw_max_age_s' in values:
            self.yaw.set_max_age(float(values['yaw_max_age_s']))
        return SetParametersResult(successful=True)

    def _restart(self) -> None:
        self.core.reset()
        self.yaw.reset()

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    def _publish(self, msg: WrenchStamped) -> None:
        self.commands += 1
        self._pub.publish(msg)

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics`` (see module docstring)."""
        new_cutoffs = self.stale_cutoffs - self._reported[0]
        new_skipped = self.skipped_inputs - self._reported[1]
        self._reported = (self.stale_cutoffs, self.skipped_inputs)
        last = self._pairs.last_key
        values = {'fall_latched': self.core.fallen, 'commands': self.commands,
                  'stale_cutoffs': self.stale_cutoffs, 'skipped_inputs': self.skipped_inputs,
                  'last_command_stamp_s': None if last is None else last * 1e-9,
                  'yaw_commands': self.yaw_commands,
                  'skipped_yaw_inputs': self.skipped_yaw_inputs}
        if self.core.fallen:
            return (diagnostics.ERROR, 'fall latch: zero torque until ~/reset or a new episode',
                    values)
        if new_cutoffs or new_skipped:
            return (diagnostics.WARN, f'{new_cutoffs} stale-input cutoff(s), {new_skipped} '
                    'non-finite torque input(s) skipped in the last period', values)
        return diagnostics.OK, 'fusing', values

    def _on_u(self, slot: str, msg: WrenchStamped) -> None:
        u = wrench_torque(msg)
        if not math.isfinite(u):
            self.skipped_inputs += 1
            self._warn(f'{slot}: non-finite torque {u!r} skipped')
            return
        self._pairs.offer(slot, stamp_key(msg.header), u)

    def _on_yaw(self, msg: WrenchStamped) -> None:
        dtau = wrench_yaw_torque(msg)
        if not math.isfinite(dtau):
            self.skipped_inputs += 1
            self.skipped_yaw_inputs += 1
            self._warn(f'yaw_torque_cmd: non-finite torque.z {dtau!r} skipped')
            return
        self.yaw_commands += 1
        if self.yaw_paired:
            self._pairs.offer('yaw', stamp_key(msg.header), dtau)
        else:
            self.yaw.offer(stamp_key(msg.header), dtau)

    def _on_imu(self, msg: Imu) -> None:
        # A non-finite tilt is not skipped: the core treats it as a fall (latched zero torque).
        self._pairs.offer('imu', stamp_key(msg.header), imu_pitch(msg)[0])

    def _compute(self, key: int, parts: dict[str, Any]) -> WrenchStamped:
        was_fallen = self.core.fallen
        u = self.core.fuse(parts['u_theta'], parts['u_x'], parts['imu'])
        if self.core.fallen and not was_fallen:
            self.get_logger().warning(
                f'|theta| = {math.degrees(abs(parts["imu"])):.1f} deg beyond the fall cutoff: '
                'torque cut to zero until ~/reset')
            self.diagnostics.publish_update()
        dtau = parts['yaw'] if self.yaw_paired else self.yaw.at(key)
        return make_wrench(key, u, torque_z=self.core.yaw_torque(u, dtau))

    def _on_stale_check(self) -> None:
        if self._pairs.first_key is None:
            return  # no answer yet this episode: nodes still starting, nothing went stale
        timeout = float(self.get_parameter('stale_timeout_s').value)
        expired = self._pairs.expired(timeout)
        if not expired:
            return
        key = expired[-1]
        self.stale_cutoffs += 1
        self._warn(f'inputs for the sample stamped {key * 1e-9:.3f} s incomplete after '
                   f'{timeout} s: publishing zero torque')
        self._pairs.answer(key, make_wrench(key, 0.0))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        self._restart()
        self._pairs.reset()
        response.success = True
        response.message = 'fusion reset (fall latch cleared)'
        return response


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control fusion``."""
    run_node(FusionNode, args)


if __name__ == '__main__':
    main()
