"""ROS 2 serial bridge node: the real robot (or the simulated board) behind the plant's interface.

The sensor and command topics of the plant node (balancebot_sim.plant_node), so the bringup swaps
one for the other (no ``plant/*`` topics, no ``~/reset``; ``/clock`` only with ``publish_clock``):

* publishes ``imu/data_raw`` (sensor_msgs/Imu, sensor-data QoS, frame ``imu_link``, no orientation:
  covariance[0] = -1; MPU6050 counts scaled to rad/s and m/s^2 at the configured full scales,
  REP-103 body axes through ``imu_axis_map``) and ``joint_states`` (sensor_msgs/JointState,
  ``left_wheel_joint``/``right_wheel_joint``: wheel angle relative to the body from the encoder
  counts, rad, and its finite difference over the board time, rad/s);
* consumes ``wheel_torque_cmd`` (geometry_msgs/WrenchStamped, reliable depth 10, torque.y = total
  wheel torque N*m, + forward; torque.z = yaw torque ``tau_R - tau_L`` N*m, + turns left; stamped
  with the sample it answers) and sends the (left, right) PWM pair from
  :func:`balancebot_bridge.motor_map.torques_to_pwm` at each wheel's measured speed (the yaw
  torque limited to the headroom the total leaves; torque.z = 0 is the equal split of before);
* publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period_s``;
* **arming**: the board boots disarmed and ignores PWM until armed. ``~/arm``
  (std_srvs/SetBool: true arms once the board is configured, false disarms) is the only way to
  arm (``auto_arm``, default false, arms after every configuration: tests and HIL only); every
  reconnect, board reboot and CONFIG comes back disarmed. **E-stop**: ``~/estop``
  (std_srvs/Trigger) or any message on ``estop`` (std_msgs/Empty) sends ARM 0 at once (the board
  cuts the motors on arrival, within one period) and disarms until the next ``~/arm``; so does
  a TILT fault raised while armed (the board's fall cutoff, which the board itself clears again
  below half the limit: the bridge latches it, counted as ``tilt_disarms``);
* **hold mode**: after the board's configuration the bridge sends HOLD_CONFIG (``hold_gains``
  converted to the board's duty units with the motor map, ``hold_after_s``, ``hold_timeout_s``,
  ``hold_handback_periods``); with hold on, the host watchdog no longer sends PWM 0 on stale
  commands (the board balances by itself and stops after ``hold_timeout_s``).

Sample k is stamped with its board time mapped to the node clock: offset = the smallest
``t_rx - t_board`` seen (the least-delayed frame), allowed to creep up by ``CLOCK_SLEW`` s/s to
follow crystal drift. The node's own command watchdog sends PWM 0 once commands are older than
``command_timeout_s``; the board stops the motors by itself after ``board_watchdog_ms``. On
shutdown the node sends PWM 0 and ARM 0 before closing the port. The link itself runs in its own
OS process (:mod:`balancebot_bridge.link_process`, ``link_process: true``) so that a
``publish()`` blocked inside DDS (GIL held) delays commands but never silences the link.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from typing import Any

import numpy as np
from balancebot_node_helpers.node_main import run_node
from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Empty
from std_srvs.srv import SetBool, Trigger

from balancebot_bridge import hold, motor_map
from balancebot_bridge import protocol as p
from balancebot_bridge.link import SerialLink
from balancebot_bridge.link_process import LinkProcess
from balancebot_node_helpers import diagnostics

WHEEL_JOINTS = ('left_wheel_joint', 'right_wheel_joint')
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
STANDARD_GRAVITY = 9.80665
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
CLOCK_SLEW = 1e-3  # s/s the board->host offset may grow per second (crystal drift)
WINDOW = 2000      # samples kept for the latency percentiles


def _set_stamp(header: Any, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _pct(values: deque[float], q: float) -> float:
    return float(np.percentile(np.fromiter(values, float), q)) if values else math.nan


def ack_name(result: int) -> str:
    """Name of an ACK result code; a code this host does not know (newer firmware) by number."""
    try:
        return p.AckResult(result).name
    except ValueError:
        return f'unknown result code {result}'


def axis_map_matrix(axis_map: list[int]) -> np.ndarray:
    """Signed 1-based chip-axis indices for body x, y, z -> 3x3 matrix (body = M @ chip)."""
    if len(axis_map) != 3 or sorted(abs(int(a)) for a in axis_map) != [1, 2, 3]:
        msg = f'imu_axis_map must be a signed permutation of [1, 2, 3], got {axis_map!r}'
        raise ValueError(msg)
    m = np.zeros((3, 3))
    for row, a in enumerate(axis_map):
        m[row, abs(int(a)) - 1] = math.copysign(1.0, a)
    return m


class BoardClock:
    """Unwrap the board's u32 microsecond clock and map it to host time (see module docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the board clock (after a board reset)."""
        self._last_raw: int | None = None
        self._wraps = 0
        self.offset_s: float | None = None
        self._last_host = 0.0

    def board_s(self, t_us: int) -> float:
        """Unwrapped board time, s."""
        if self._last_raw is not None and t_us < self._last_raw - 0x80000000:
            self._wraps += 1
        self._last_raw = t_us
        return (self._wraps * 2**32 + t_us) * 1e-6

    def to_host(self, board_s: float, host_rx_s: float) -> float:
        """Host time of the board instant ``board_s`` given the frame's arrival time."""
        measured = host_rx_s - board_s
        if self.offset_s is None or measured < self.offset_s:
            self.offset_s = measured
        else:
            self.offset_s = min(measured, self.offset_s
                                + CLOCK_SLEW * max(0.0, host_rx_s - self._last_host))
        self._last_host = host_rx_s
        return board_s + self.offset_s


class SerialBridgeNode(NumericParametersMixin, Node):
    """Serial bridge to the Mega 2560 firmware (see module docstring)."""

    def __init__(self, node_name: str = 'serial_bridge', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        gp = self.get_parameter
        self._accel_range = int(gp('accel_range_g').value)
        self._gyro_range = int(gp('gyro_range_dps').value)
        if self._accel_range not in ACCEL_LSB_PER_G:
            msg = (f'accel_range_g must be one of {sorted(ACCEL_LSB_PER_G)}, '
                   f'got {self._accel_range}')
            raise ValueError(msg)
        if self._gyro_range not in GYRO_LSB_PER_DPS:
            msg = (f'gyro_range_dps must be one of {sorted(GYRO_LSB_PER_DPS)}, '
                   f'got {self._gyro_range}')
            raise ValueError(msg)
        self._axes = axis_map_matrix(list(gp('imu_axis_map').value))
        self._accel_scale = STANDARD_GRAVITY / ACCEL_LSB_PER_G[self._accel_range]
        self._gyro_scale = math.radians(1.0) / GYRO_LSB_PER_DPS[self._gyro_range]
        self._rad_per_count = 2.0 * math.pi / int(gp('encoder_counts_per_rev').value)
        self._frame_id = str(gp('frame_id').value)
        # imu/data_raw covariances (diagonal): the noise model's variances.
        self._gyro_var = float(gp('gyro_noise_std_radps').value) ** 2
        self._accel_var = float(gp('accel_noise_std_mps2').value) ** 2
        self._stamp_board = str(gp('stamp_source').value) == 'board'
        if str(gp('stamp_source').value) not in ('host', 'board'):
            msg = f"stamp_source must be 'host' or 'board', got {gp('stamp_source').value!r}"
            raise ValueError(msg)
        self._config = p.ConfigFrame(
            rate_hz=int(gp('sample_rate_hz').value), accel_range_g=self._accel_range,
            gyro_range_dps=self._gyro_range, watchdog_ms=int(gp('board_watchdog_ms').value),
            fall_limit_cdeg=round(float(gp('fall_limit_deg').value) * 100.0),
            dlpf=int(gp('dlpf_cfg').value))
        check = self._config.check()
        if check != p.AckResult.OK:
            msg = f'board configuration rejected ({check.name}): {self._config}'
            raise ValueError(msg)
        self._motor = self._motor_params()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._imu_pub = self.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        self._joint_pub = self.create_publisher(JointState, 'joint_states',
                                                qos_profile_sensor_data)
        self._diag = diagnostics.Diagnostics(self, 'serial link',
                                             hardware_id=str(gp('port').value))
        self._clock_pub = (self.create_publisher(ClockMsg, '/clock', 10)
                           if gp('publish_clock').value else None)
        self._cmd_sub = self.create_subscription(WrenchStamped, 'wheel_torque_cmd',
                                                 self._on_command, COMMAND_QOS)
        self._hold = self._hold_config()
        self._auto_arm = bool(gp('auto_arm').value)
        self._arm_srv = self.create_service(SetBool, '~/arm', self._on_arm)
        self._estop_srv = self.create_service(Trigger, '~/estop', self._on_estop_srv)
        self._estop_sub = self.create_subscription(Empty, 'estop', self._on_estop_msg, 10)

        self._lock = threading.Lock()
        self._board_clock = BoardClock()
        self._seq = p.SeqTracker()
        self._samples: OrderedDict[int, tuple[int, float]] = OrderedDict()  # stamp -> seq, t_rx
        self._prev_enc: tuple[int, int] | None = None
        self._prev_board_s = 0.0
        self._wheel_speed = (0.0, 0.0)
        self._configured = False
        self._config_sent_s = -math.inf
        self._config_seq: int | None = None
        self._board_faults = 0
        self._board_status = 0
        self._board_rx_errors = 0
        self._fault_events = 0
        self._board_resets = 0
        self._reset_cause = 0
        self._firmware_version = 0
        self._sensor_frames = 0
        self._frames_in_period = 0
        self._last_diag_s = time.monotonic()
        self._frame_rate_hz = 0.0
        self._last_cmd_wall: float | None = None
        self._last_cmd_stamp = -1      # newest command stamp sent (ns); -1: none since a restart
        self._last_sample_stamp = -1   # newest sample stamp published (ns)
        self._old_stamp_commands = 0
        self._stale = True
        self._commands = 0
        self._unmatched_commands = 0
        self._rejected_commands = 0
        self._stale_stops = 0
        self._last_pwm = (0, 0)
        self._rtt_ms: deque[float] = deque(maxlen=WINDOW)
        self._ctrl_ms: deque[float] = deque(maxlen=WINDOW)
        self._arm_wanted = False
        self._board_armed = threading.Event()
        self._hold_acked = False
        self._hold_sent_s = -math.inf
        self._board_mode = p.Mode.DISARMED
        self._mode_changes = 0
        self._hold_entries = 0
        self._hold_handbacks = 0
        self._estops = 0
        self._tilt_disarms = 0
        self._board_tilt = False    # the TILT fault bit of the last SENSOR frame
        self._commands_disarmed = 0
        self._stale_events = 0
        self._host_alive = False
        self._host_silent_events = 0

        link_cls = LinkProcess if gp('link_process').value else SerialLink
        self._link = link_cls(
            str(gp('port').value), int(gp('baud_rate').value), self._on_frame,
            on_connect=self._on_connect, on_disconnect=self._on_disconnect,
            reset_wait_s=float(gp('reset_wait_s').value),
            reconnect_period_s=float(gp('reconnect_period_s').value),
            link_timeout_s=float(gp('link_timeout_s').value),
            log=lambda m: self.get_logger().info(m),
            heartbeat_period_s=float(gp('heartbeat_period_s').value))
        self._hb_timer = self.create_timer(float(gp('heartbeat_period_s').value),
                                           self._on_heartbeat)
        self._wd_timer = self.create_timer(0.01, self._on_watchdog)
        self._diag_timer = self.create_timer(float(gp('diagnostics_period_s').value),
                                             self.publish_diagnostics)
        self._link.start()
        self.get_logger().info(f'serial bridge on {self._link.port} at {self._link.baud} baud')

    # ------------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        def ro(desc: str, **kw: Any) -> ParameterDescriptor:
            return ParameterDescriptor(description=desc, read_only=True, **kw)

        def frange(lo: float, hi: float) -> list[FloatingPointRange]:
            return [FloatingPointRange(from_value=lo, to_value=hi)]

        def irange(lo: int, hi: int) -> list[IntegerRange]:
            return [IntegerRange(from_value=lo, to_value=hi, step=1)]

        d = self.declare_parameter
        d('port', '/dev/ttyACM0', ro('Serial device of the board (a /dev/serial/by-id link '
                                     'survives re-enumeration).'))
        d('baud_rate', 115200, ro('UART baud rate (the firmware uses 115200).',
                                  integer_range=irange(9600, 2000000)))
        d('sample_rate_hz', 100, ro('Sensor frame rate sent in CONFIG (50, 100 or 200 Hz).',
                                    integer_range=irange(50, 200)))
        d('accel_range_g', 4, ro('MPU6050 accelerometer full scale, g (2, 4, 8, 16).',
                                 integer_range=irange(2, 16)))
        d('gyro_range_dps', 500, ro('MPU6050 gyro full scale, deg/s (250, 500, 1000, 2000).',
                                    integer_range=irange(250, 2000)))
        d('dlpf_cfg', 3, ro('MPU6050 DLPF_CFG (3: 44 Hz accel / 42 Hz gyro bandwidth).',
                            integer_range=irange(0, 6)))
        d('board_watchdog_ms', 100, ro('Board failsafe: motors off after this long without a '
                                       'valid PWM frame, ms.', integer_range=irange(10, 1000)))
        d('fall_limit_deg', 45.0, ro('Board failsafe: motors off beyond this |tilt|, deg.',
                                     floating_point_range=frange(5.0, 90.0)))
        d('imu_axis_map', [1, 2, 3], ro('Body x, y, z as signed 1-based MPU6050 axes '
                                        '(e.g. [2, -1, 3] for a chip rotated 90 deg).'))
        d('encoder_counts_per_rev', 2200, ro('Encoder counts per wheel revolution (x4).',
                                             integer_range=irange(1, 10**7)))
        d('frame_id', 'imu_link', ro('frame_id of imu/data_raw.'))
        d('gyro_noise_std_radps', 0.03, ro('Gyro white-noise std per axis, rad/s: imu/data_raw '
                                           'angular_velocity_covariance = std^2 on the diagonal '
                                           "(default: the paper's sensor noise, the simulation's "
                                           'sensor_std; measure the board at rest).',
                                           floating_point_range=frange(0.0, 10.0)))
        d('accel_noise_std_mps2', 0.294, ro('Accelerometer white-noise std per axis, m/s^2: '
                                            'linear_acceleration_covariance = std^2 on the '
                                            "diagonal (default: the paper's sensor_std * g).",
                                            floating_point_range=frange(0.0, 100.0)))
        d('stamp_source', 'host', ro('host: board time mapped to the node clock (the robot); '
                                     'board: the board time itself (simulated board in '
                                     'lockstep, with publish_clock and use_sim_time).'))
        d('publish_clock', False, ro('Publish /clock with the board time of every sample.'))
        d('reset_wait_s', 2.0, ro('After opening the port wait this long (or until HELLO) for '
                                  'the DTR-triggered bootloader to hand over, s.',
                                  floating_point_range=frange(0.0, 10.0)))
        d('reconnect_period_s', 1.0, ro('Retry period for reopening a lost port, s.',
                                        floating_point_range=frange(0.05, 60.0)))
        d('link_timeout_s', 0.5, ro('Reopen the port when no byte arrived for this long, s.',
                                    floating_point_range=frange(0.0, 60.0)))
        d('heartbeat_period_s', 0.1, ro('Heartbeat (round-trip probe) period, s.',
                                        floating_point_range=frange(0.01, 10.0)))
        d('diagnostics_period_s', 1.0, ro('/diagnostics period, s.',
                                          floating_point_range=frange(0.05, 60.0)))
        d('command_timeout_s', 0.1, ParameterDescriptor(
            description='Host watchdog: send PWM 0 once the newest wheel_torque_cmd is older '
                        'than this (wall clock), s. Larger values keep the last torque longer.',
            floating_point_range=frange(0.01, 5.0)))
        d('supply_voltage_v', 12.0, ro('Battery voltage at the L298N, V.',
                                       floating_point_range=frange(1.0, 48.0)))
        d('driver_drop_v', 2.0, ro('L298N saturation drop, V.',
                                   floating_point_range=frange(0.0, 10.0)))
        d('rated_voltage_v', 12.0, ro('Motor rated voltage of the stall/no-load data, V.',
                                      floating_point_range=frange(1.0, 48.0)))
        d('stall_torque_nm', 1.2, ro('Stall torque of ONE motor at the rated voltage, N*m.',
                                     floating_point_range=frange(0.001, 100.0)))
        d('no_load_speed_radps', 20.94, ro('No-load speed of ONE motor at the rated voltage, '
                                           'rad/s.', floating_point_range=frange(0.1, 1000.0)))
        d('pwm_dead_zone', 20, ParameterDescriptor(
            description='Largest PWM that does not turn the wheel; the map adds it to every '
                        'non-zero command (dead-zone compensation). Too large: chatter around 0.',
            integer_range=irange(0, 200)))
        d('back_emf_compensation', False, ParameterDescriptor(
            description='Invert the back-EMF with the measured wheel speed (else the linear map '
                        'duty = torque / stall torque). The measured speed lags by Ts/2, which '
                        'over-delivers alternating torques: see docs/serial-protocol.md.'))
        d('link_process', True, ro('Run the serial link (read, decode, writes, reconnect) in its '
                                   'own OS process, where a publish() blocked in DDS cannot '
                                   'stop it (link_process.py); false: a thread of this node.'))
        d('auto_arm', False, ro('Arm the board after every configuration (tests and the HIL '
                                'only; on the robot arm explicitly with ~/arm).'))
        d('hold_after_s', 0.025, ro('Board hold mode: the on-board law balances once the newest '
                                    'PWM is older than this, s (0: hold off, the board '
                                    'watchdog stops the motors).',
                                    floating_point_range=frange(0.0, 1.0)))
        d('hold_timeout_s', 1.5, ro('Board hold mode: motors off once the newest PWM is older '
                                    'than this, s (> hold_after_s).',
                                    floating_point_range=frange(0.02, 5.0)))
        d('hold_handback_periods', 5, ro('Board hold mode: sample periods over which the output '
                                         'blends back to the host PWM.',
                                         integer_range=irange(0, 50)))
        d('hold_gains', [12.43, 1.05, 0.047], ro(
            'Board hold law torque gains [N*m/rad tilt, N*m/(rad/s) tilt rate, N*m/(rad/s) '
            'wheel speed relative to the body] (+ drives forward). Default: the LQR of case1 '
            'with no position weight, q = (0, 4, 365, 1), r = 1, rewritten on these inputs.'))

    def _motor_params(self, **override: Any) -> motor_map.MotorParams:
        gp = self.get_parameter
        values = {name: gp(name).value for name in (
            'supply_voltage_v', 'driver_drop_v', 'rated_voltage_v', 'stall_torque_nm',
            'no_load_speed_radps', 'pwm_dead_zone', 'back_emf_compensation')}
        values.update(override)
        return motor_map.MotorParams(
            supply_voltage_v=float(values['supply_voltage_v']),
            driver_drop_v=float(values['driver_drop_v']),
            rated_voltage_v=float(values['rated_voltage_v']),
            stall_torque_nm=float(values['stall_torque_nm']),
            no_load_speed_radps=float(values['no_load_speed_radps']),
            pwm_dead_zone=int(values['pwm_dead_zone']),
            back_emf_compensation=bool(values['back_emf_compensation']))

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        override = {q.name: q.value for q in params
                    if q.name in ('pwm_dead_zone', 'back_emf_compensation')}
        if override:
            try:
                motor = self._motor_params(**override)
            except (motor_map.MotorMapError, TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self._motor = motor
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------ link
    def _hold_config(self) -> p.HoldConfigFrame:
        gp = self.get_parameter
        after = float(gp('hold_after_s').value)
        timeout = float(gp('hold_timeout_s').value)
        gains = [float(v) for v in gp('hold_gains').value]
        if len(gains) != 3 or not all(math.isfinite(g) for g in gains):
            msg = f'hold_gains must be 3 finite values, got {gains!r}'
            raise ValueError(msg)
        cfg = hold.gains_to_config(
            *gains, full_duty_torque_nm=self._motor.full_duty_torque_nm,
            counts_per_rev=int(gp('encoder_counts_per_rev').value),
            after_ms=round(after * 1000.0), timeout_ms=round(timeout * 1000.0),
            handback_ticks=int(gp('hold_handback_periods').value),
            dead_zone=int(gp('pwm_dead_zone').value))
        check = cfg.check()
        if check != p.AckResult.OK:
            msg = f'hold configuration rejected ({check.name}): {cfg}'
            raise ValueError(msg)
        return cfg

    def _on_connect(self) -> None:
        self._send_config()

    def _on_disconnect(self, reason: str) -> None:
        with self._lock:
            self._configured = False
            self._hold_acked = False
            self._arm_wanted = False   # a reconnect comes back disarmed
            self._board_armed.clear()
            self._restart_stamps()
        self.get_logger().warning(f'board link lost ({reason}); reconnecting (disarmed)')

    # -------------------------------------------------------------------------- arming
    def arm(self, on: bool) -> tuple[bool, str]:
        """Arm (wait up to 0.5 s for the board's ARMED bit) or disarm; (success, message).

        An arm that is not confirmed within 0.5 s is withdrawn (ARM 0): the caller was told it
        failed, so the board must not arm later on a repeated ARM 1; the caller retries.
        """
        if not on:
            self._disarm()
            return True, 'disarm sent'
        with self._lock:   # decided against _on_disconnect / _on_hello, which clear it
            ready = self._link.connected.is_set() and self._configured and self._hold_acked
            if ready:
                self._arm_wanted = True
        if not ready:
            return False, 'board not connected and configured yet'
        self._link.send(p.ArmFrame(1))
        if self._board_armed.wait(0.5):
            self.get_logger().info('board armed')
            return True, 'armed'
        self._disarm()
        return False, 'the board did not report ARMED within 0.5 s: disarmed again (retry ~/arm)'

    def _disarm(self) -> None:
        with self._lock:
            self._arm_wanted = False
        for _ in range(2):
            self._link.send(p.ArmFrame(0))

    def estop(self, source: str) -> None:
        """Disarm at once (motors off on the board); stays disarmed until ~/arm."""
        self._estops += 1
        self.arm(False)
        self._last_pwm = (0, 0)
        self.get_logger().warning(f'E-STOP ({source}): board disarmed')

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message = self.arm(bool(request.data))
        return response

    def _on_estop_srv(self, _request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        self.estop('~/estop service')
        response.success, response.message = True, 'disarmed'
        return response

    def _on_estop_msg(self, _msg: Empty) -> None:
        self.estop('estop topic')

    def _send_config(self) -> None:
        self._config_seq = self._link.send(self._config)
        self._config_sent_s = time.monotonic()

    def _send_hold(self) -> None:
        self._link.send(self._hold)
        self._hold_sent_s = time.monotonic()

    def _on_frame(self, frame: p.Frame, t_rx: float) -> None:
        msg = frame.payload
        if isinstance(msg, p.HelloFrame):
            self._on_hello(msg)  # may restart the seq tracking (board reboot)
            self._seq.update(frame.seq)
            return
        if not self._seq.update(frame.seq):
            return  # duplicate or replayed frame
        if isinstance(msg, p.SensorFrame):
            self._on_sensor(frame.seq, msg, t_rx)
        elif isinstance(msg, p.HeartbeatEchoFrame):
            now_us = round(time.monotonic() * 1e6) & 0xFFFFFFFF
            rtt_us = (now_us - msg.token) & 0xFFFFFFFF
            if rtt_us < 10_000_000:
                self._rtt_ms.append(rtt_us * 1e-3)
        elif isinstance(msg, p.ConfigAckFrame):
            if msg.result == p.AckResult.OK and msg.config == self._config:
                with self._lock:
                    self._configured = True
                    self._hold_acked = False
                self.get_logger().info(f'board configured: {msg.config}')
                self._send_hold()
            else:
                self.get_logger().error(
                    f'board rejected the configuration: {ack_name(msg.result)} '
                    f'(applied {msg.config})', throttle_duration_sec=5.0)
        elif isinstance(msg, p.HoldAckFrame):
            if msg.result == p.AckResult.OK and msg.config == self._hold:
                with self._lock:
                    first = not self._hold_acked
                    self._hold_acked = True
                    if first and self._auto_arm:
                        self._arm_wanted = True
                if first:
                    self.get_logger().info(f'board hold mode configured: {msg.config}')
                    if self._auto_arm:
                        self._link.send(p.ArmFrame(1))
            else:
                self.get_logger().error(
                    f'board rejected the hold configuration: {ack_name(msg.result)}',
                    throttle_duration_sec=5.0)
        elif isinstance(msg, p.FaultFrame):
            self._fault_events += 1
            self._board_faults = msg.faults
            interesting = msg.raised & ~p.Fault.RX_ERROR
            if interesting:
                names = [f.name for f in p.Fault if f & interesting]
                self.get_logger().warning(f'board fault raised: {"|".join(names)}',
                                          throttle_duration_sec=1.0)

    def _on_hello(self, msg: p.HelloFrame) -> None:
        with self._lock:
            self._firmware_version = msg.firmware_version
            self._reset_cause = msg.reset_cause
            if not self._configured and time.monotonic() - self._config_sent_s < 0.3:
                return  # a periodic HELLO just after our CONFIG: the ACK is on its way
            if self._configured:
                self._board_resets += 1  # an unexpected reboot (brown-out, watchdog, DTR)
            self._configured = False
            self._hold_acked = False
            self._arm_wanted = False   # a rebooted board is disarmed: so are we
            self._board_armed.clear()
            self._board_clock.reset()
            self._seq.reset()
            self._prev_enc = None
            self._restart_stamps()
        self.get_logger().info(f'board HELLO: firmware 0x{msg.firmware_version:04x}, reset '
                               f'cause 0x{msg.reset_cause:02x}; sending CONFIG')
        if self._link.connected.is_set():
            self._send_config()

    def _restart_stamps(self) -> None:
        """Forget the newest command and sample stamps: the sample stamps restart.

        A board reboot, a reconnect or a backward step of the board time: commands answering
        the new samples must not be dropped as older than the last one sent.
        """
        self._last_cmd_stamp = -1
        self._last_sample_stamp = -1

    def _on_sensor(self, seq: int, msg: p.SensorFrame, t_rx: float) -> None:
        board_s = self._board_clock.board_s(msg.t_us)
        host_s = self._board_clock.to_host(board_s, t_rx)
        if self._stamp_board:
            stamp_ns = round(board_s * 1e9)
        else:
            # host_s is on the monotonic clock; shift it onto the node clock (ROS time).
            ros_now_ns = self.get_clock().now().nanoseconds
            stamp_ns = round(ros_now_ns + (host_s - time.monotonic()) * 1e9)
        if self._clock_pub is not None:
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
            self._clock_pub.publish(clock)
        enc = msg.encoders
        if self._prev_enc is None:
            vel = (0.0, 0.0)
        else:
            dt = board_s - self._prev_board_s
            vel = tuple(((e - pe) * self._rad_per_count / dt) if dt > 0 else 0.0
                        for e, pe in zip(enc, self._prev_enc, strict=True))
        self._prev_enc, self._prev_board_s = enc, board_s
        self._wheel_speed = (float(vel[0]), float(vel[1]))
        self._board_faults, self._board_status = msg.faults, msg.status
        tilt = bool(msg.faults & p.Fault.TILT)
        if tilt and not self._board_tilt and self._arm_wanted:
            # The board's fall cutoff clears again below half the limit (a robot lifted up):
            # the bridge latches a fall while armed, no PWM until an explicit ~/arm (an arm
            # while the robot lies there is the operator's decision: the board's own cutoff
            # keeps the motors off until it is upright).
            self._tilt_disarms += 1
            self.estop('the board reported TILT (fall cutoff); ~/arm to drive again')
        self._board_tilt = tilt
        if self._host_alive and not msg.status & p.Status.HOST_ALIVE:
            self._host_silent_events += 1   # the board heard no heartbeat for 0.5 s
        self._host_alive = bool(msg.status & p.Status.HOST_ALIVE)
        if msg.status & p.Status.ARMED:
            self._board_armed.set()
        else:
            self._board_armed.clear()
        if msg.mode != self._board_mode:
            self._mode_changes += 1
            self._board_mode = msg.mode
        self._hold_entries, self._hold_handbacks = msg.hold_entries, msg.hold_handbacks
        self._board_rx_errors = msg.rx_errors
        self._sensor_frames += 1
        self._frames_in_period += 1
        with self._lock:
            if stamp_ns < self._last_sample_stamp:
                self._restart_stamps()   # the board time went back (reboot without HELLO)
            self._last_sample_stamp = stamp_ns
            self._samples[stamp_ns] = (seq, t_rx)
            while len(self._samples) > 200:
                self._samples.popitem(last=False)

        accel = self._axes @ (np.asarray(msg.accel, float) * self._accel_scale)
        gyro = self._axes @ (np.asarray(msg.gyro, float) * self._gyro_scale)
        joint = JointState()
        _set_stamp(joint.header, stamp_ns)
        joint.header.frame_id = 'base_link'
        joint.name = list(WHEEL_JOINTS)
        joint.position = [e * self._rad_per_count for e in enc]
        joint.velocity = list(self._wheel_speed)
        imu = Imu()
        _set_stamp(imu.header, stamp_ns)
        imu.header.frame_id = self._frame_id
        imu.orientation_covariance[0] = -1.0
        for i in (0, 4, 8):
            imu.angular_velocity_covariance[i] = self._gyro_var
            imu.linear_acceleration_covariance[i] = self._accel_var
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = (
            float(v) for v in gyro)
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (
            float(v) for v in accel)
        self._joint_pub.publish(joint)
        self._imu_pub.publish(imu)

    # -------------------------------------------------------------------------- commands
    def _on_command(self, msg: WrenchStamped) -> None:
        torque = float(msg.wrench.torque.y)
        yaw_torque = float(msg.wrench.torque.z)
        if not (math.isfinite(torque) and math.isfinite(yaw_torque)):
            self._rejected_commands += 1
            self.get_logger().warning(
                f'non-finite torque command (y {torque!r}, z {yaw_torque!r}) ignored',
                throttle_duration_sec=1.0)
            return
        stamp = _stamp_ns(msg.header)
        if stamp < self._last_cmd_stamp:
            self._old_stamp_commands += 1
            self.get_logger().warning(
                'wheel_torque_cmd older than one already sent ignored', throttle_duration_sec=1.0)
            return
        if not self._arm_wanted:
            self._commands_disarmed += 1   # the board would ignore it anyway
            return
        with self._lock:
            entry = self._samples.get(stamp)
        if entry is None:
            self._unmatched_commands += 1
            sensor_seq = self._seq.last or 0
        else:
            sensor_seq = entry[0]
        pwm = motor_map.torques_to_pwm(torque, yaw_torque, self._wheel_speed, self._motor)
        sent = self._link.send(p.PwmFrame(pwm[0], pwm[1], sensor_seq))
        now = time.monotonic()
        self._last_cmd_stamp = stamp
        self._last_cmd_wall = now
        self._stale = False
        self._commands += 1
        self._last_pwm = pwm
        if sent is not None and entry is not None and stamp != getattr(self, '_lat_stamp', -1):
            self._lat_stamp = stamp
            self._ctrl_ms.append((now - entry[1]) * 1e3)

    def _on_watchdog(self) -> None:
        timeout = float(self.get_parameter('command_timeout_s').value)
        last = self._last_cmd_wall
        if self._stale or last is None or time.monotonic() - last <= timeout:
            return
        self._stale = True
        self._stale_events += 1
        if self._hold.enabled:
            return   # the board's hold mode takes over; PWM 0 would end it
        self._stale_stops += 1
        self._last_pwm = (0, 0)
        self._link.send(p.PwmFrame(0, 0, self._seq.last or 0))
        self.get_logger().warning(f'no wheel_torque_cmd for > {timeout} s: PWM 0 sent',
                                  throttle_duration_sec=1.0)

    def _on_heartbeat(self) -> None:
        # The heartbeats themselves are sent by the link (its own process): here only the
        # repeats of frames the board has not confirmed yet.
        if not self._link.connected.is_set():
            return
        now = time.monotonic()
        if not self._configured and now - self._config_sent_s > 0.5:
            self._send_config()
        elif self._configured and not self._hold_acked and now - self._hold_sent_s > 0.5:
            self._send_hold()
        elif self._arm_wanted and not self._board_armed.is_set():
            self._link.send(p.ArmFrame(1))   # a lost ARM frame: repeat until ARMED is seen
        elif not self._arm_wanted and self._board_armed.is_set():
            self._link.send(p.ArmFrame(0))   # a lost disarm: repeat

    # ----------------------------------------------------------------------- diagnostics
    def link_statistics(self) -> dict[str, float | int | str]:
        """Everything /diagnostics reports, as a dict (also used by the HIL runner)."""
        dec = self._link.decoder.stats
        ls = self._link.stats
        return {
            'connected': int(self._link.connected.is_set()),
            'configured': int(self._configured),
            'frame_rate_hz': round(self._frame_rate_hz, 2),
            'sensor_frames': self._sensor_frames,
            'frames_rx': dec.frames,
            'bytes_rx': dec.bytes,
            'crc_errors': dec.crc_errors,
            'cobs_errors': dec.cobs_errors,
            'length_errors': dec.length_errors,
            'other_decode_errors': dec.version_errors + dec.type_errors + dec.overflows,
            'rejected_frames': dec.rejected,
            'dropped_seq': self._seq.dropped,
            'duplicated_seq': self._seq.duplicated,
            'seq_resyncs': self._seq.resyncs,
            'rtt_ms_p50': round(_pct(self._rtt_ms, 50), 3),
            'rtt_ms_p99': round(_pct(self._rtt_ms, 99), 3),
            'control_latency_ms_p50': round(_pct(self._ctrl_ms, 50), 3),
            'control_latency_ms_p99': round(_pct(self._ctrl_ms, 99), 3),
            'commands': self._commands,
            'last_pwm_left': int(self._last_pwm[0]),
            'last_pwm_right': int(self._last_pwm[1]),
            'unmatched_commands': self._unmatched_commands,
            'non_finite_commands': self._rejected_commands,
            'old_stamp_commands': self._old_stamp_commands,
            'stale_command_stops': self._stale_stops,
            'stale_command_events': self._stale_events,
            'arm_requested': int(self._arm_wanted),
            'board_armed': int(self._board_armed.is_set()),
            'estops': self._estops,
            'tilt_disarms': self._tilt_disarms,
            'commands_while_disarmed': self._commands_disarmed,
            'hold_configured': int(self._hold_acked),
            'board_mode': p.Mode(self._board_mode).name if self._board_mode in iter(p.Mode)
            else str(self._board_mode),
            'board_mode_changes': self._mode_changes,
            'hold_entries': self._hold_entries,
            'hold_handbacks': self._hold_handbacks,
            'frames_tx': ls.frames_tx,
            'tx_dropped': ls.tx_dropped,
            'connects': ls.connects,
            'disconnects': ls.disconnects,
            'stale_link_timeouts': ls.stale_timeouts,
            'board_faults': self._board_faults,
            'board_fault_names': '|'.join(f.name for f in p.Fault if f & self._board_faults),
            'board_fault_events': self._fault_events,
            'board_status': self._board_status,
            'board_rx_errors': self._board_rx_errors,
            'board_resets': self._board_resets,
            'firmware_version': self._firmware_version,
            # DDS matching seen by this node's own endpoints. Fast DDS can hold a publish call
            # (and, as rclpy keeps the GIL there, the whole process) for ~0.3 s while a new
            # subscriber is matched: release the robot only once these are complete.
            'board_host_silent_events': self._host_silent_events,
            'frame_handler_errors': getattr(self._link, 'frame_handler_errors', 0),
            'link_process_pid': getattr(self._link, 'child_pid', None) or 0,
            'ipc_dropped_to_link': getattr(self._link, 'ipc_dropped_to_link', 0),
            'ipc_dropped_to_node': getattr(self._link, 'ipc_dropped_to_node', 0),
            'imu_subscribers': self._imu_pub.get_subscription_count(),
            'joint_state_subscribers': self._joint_pub.get_subscription_count(),
            'command_publishers': self._cmd_sub.get_publisher_count(),
        }

    def publish_diagnostics(self) -> None:
        """Publish the link status on /diagnostics."""
        now = time.monotonic()
        dt = now - self._last_diag_s
        if dt > 0:
            self._frame_rate_hz = self._frames_in_period / dt
        self._frames_in_period = 0
        self._last_diag_s = now
        stats = self.link_statistics()
        expected = self._config.rate_hz
        if not self._link.connected.is_set():
            level, message = diagnostics.ERROR, 'disconnected'
        elif self._board_faults & (p.Fault.TILT | p.Fault.IMU):
            level, message = diagnostics.ERROR, f'board fault {stats["board_fault_names"]}'
        elif not self._configured or self._frame_rate_hz < 0.9 * expected:
            level, message = diagnostics.WARN, (
                'not configured' if not self._configured
                else f'frame rate {self._frame_rate_hz:.1f} Hz < {expected} Hz')
        elif self._board_mode in (p.Mode.HOLD, p.Mode.HANDBACK):
            level, message = diagnostics.WARN, f'board in {stats["board_mode"]} mode'
        elif not self._board_armed.is_set():
            level, message = diagnostics.OK, 'streaming, disarmed'
        else:
            level, message = diagnostics.OK, 'streaming, armed'
        self._diag.publish(level, message, stats)

    # -------------------------------------------------------------------------- shutdown
    def destroy_node(self) -> None:
        """Send PWM 0 (twice, in case one is corrupted), then close the port."""
        link = getattr(self, '_link', None)
        if link is not None:
            for _ in range(2):
                link.send(p.PwmFrame(0, 0, self._seq.last or 0))
                link.send(p.ArmFrame(0))
            link.flush()
            link.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``balancebot_bridge serial_bridge``."""
    run_node(SerialBridgeNode, args)


if __name__ == '__main__':
    main()
