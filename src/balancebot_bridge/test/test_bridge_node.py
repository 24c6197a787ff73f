"""serial_bridge node against the simulated board on a pty (real rclpy, own Context per test).

Interface and scaling, torque -> PWM, arming (~/arm) and e-stop (~/estop, estop topic), host and
board watchdogs, stop on shutdown, corrupted bytes on the link while the LQR graph balances, link
cut (unplug and silence) with reconnect, which comes back disarmed and is re-armed.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from balancebot_bridge.bridge_node import SerialBridgeNode  # noqa: E402
from balancebot_bridge.sim_board import SimBoard  # noqa: E402
from balancebot_sim.scenario import load_scenario  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Empty  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from balancebot_bridge import motor_map  # noqa: E402
from balancebot_bridge import protocol as p  # noqa: E402

pytestmark = pytest.mark.ros
TS = 0.01


class Env:
    """A context + executor; nodes added by the test are destroyed at teardown."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Any] = []
        self.boards: list[SimBoard] = []
        self.runner: Any = None

    def add(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def close(self) -> None:
        if self.runner is not None:
            self.runner.stop()
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        for board in self.boards:
            board.stop()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def env() -> Iterator[Env]:
    e = Env()
    try:
        yield e
    finally:
        e.close()


def bridge_params(board: SimBoard, **extra: Any) -> list[Parameter]:
    values = {'port': board.port, 'reset_wait_s': 0.3, 'reconnect_period_s': 0.2,
              'link_timeout_s': 0.3, 'diagnostics_period_s': 0.5, **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


def call(env: Env, node: Node, srv_type: Any, name: str, request: Any) -> Any:
    """Call a service through the test's executor; the response (fails the test on timeout)."""
    client = node.create_client(srv_type, name)
    assert env.spin_until(client.service_is_ready, 10.0), f'{name} not available'
    future = client.call_async(request)
    assert env.spin_until(future.done, 10.0), f'{name} did not answer'
    node.destroy_client(client)
    return future.result()


def arm(env: Env, node: Node, bridge: SerialBridgeNode, timeout_s: float = 10.0) -> None:
    """~/arm true until the bridge accepts it (the board must be configured first)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        req = SetBool.Request(data=True)
        if call(env, node, SetBool, f'{bridge.get_name()}/arm', req).success:
            return
        env.spin_for(0.1)
    pytest.fail('serial_bridge/arm never succeeded')


def start_board(env: Env, scenario: Any = None, **kwargs: Any) -> SimBoard:
    board = SimBoard(scenario or load_scenario('case1'), **kwargs)
    env.boards.append(board)
    return board.start()


def command_probe(env: Env) -> tuple[Node, list[Imu], Any]:
    """A probe node listening to imu/data_raw (5 samples in) with a wheel_torque_cmd publisher."""
    probe = env.add(Node('probe', context=env.context))
    imus: list[Imu] = []
    probe.create_subscription(Imu, 'imu/data_raw', imus.append, qos_profile_sensor_data)
    cmd = probe.create_publisher(WrenchStamped, 'wheel_torque_cmd', 10)
    assert env.spin_until(lambda: len(imus) >= 5, 10.0)
    return probe, imus, cmd


def test_interface_scaling_and_torque_map(env: Env) -> None:
    board = start_board(env, release_after=10**9)  # held at the initial state: a still sample
    # Host watchdog 1 s: a board thread starved for 0.1 s must not see its stop frame first.
    # hold_after_s 0: hold mode off, so the host watchdog sends PWM 0 (checked at the end).
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, command_timeout_s=1.0, hold_after_s=0.0)))
    probe = env.add(Node('probe', context=env.context))
    imus: list[Imu] = []
    joints: list[JointState] = []
    probe.create_subscription(Imu, 'imu/data_raw', imus.append, qos_profile_sensor_data)
    probe.create_subscription(JointState, 'joint_states', joints.append, qos_profile_sensor_data)
    cmd = probe.create_publisher(WrenchStamped, 'wheel_torque_cmd', 10)
    assert env.spin_until(lambda: len(imus) >= 20 and len(joints) >= 20, 10.0)
    sample = board.sim.sample
    m = imus[-1]
    assert m.header.frame_id == 'imu_link' and m.orientation_covariance[0] == -1.0
    acc = [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
    gyr = [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
    # One LSB at +-4 g / +-500 deg/s.
    np.testing.assert_allclose(acc, sample.accel_mps2, atol=9.80665 / 8192)
    np.testing.assert_allclose(gyr, sample.gyro_radps, atol=math.radians(1 / 65.5))
    j = joints[-1]
    assert list(j.name) == ['left_wheel_joint', 'right_wheel_joint']
    np.testing.assert_allclose(j.position, sample.wheel_angle_rad, atol=1e-12)
    stamps = [i.header.stamp.sec + i.header.stamp.nanosec * 1e-9 for i in imus[-10:]]
    # Board time, not arrival time: steps of exactly Ts (+ the offset slew of <= 10 us), except
    # where a frame arriving faster than all before lowers the offset (once or twice at most).
    steps = np.diff(stamps)
    assert np.sum(np.abs(steps - TS) < 1e-4) >= len(steps) - 2, steps

    # Disarmed: a command is not sent (and the board would ignore it).
    msg = WrenchStamped()
    msg.header = imus[-1].header
    msg.wrench.torque.y = 0.5
    cmd.publish(msg)
    assert env.spin_until(lambda: bridge.link_statistics()['commands_while_disarmed'] == 1, 5.0)
    assert board.stats.pwm_frames == 0 and board.stats.pwm_ignored_disarmed == 0
    arm(env, probe, bridge)
    assert board.armed and bridge.link_statistics()['board_armed'] == 1
    # A torque command stamped with the last sample reaches the board as the mapped PWM pair.
    before = board.stats.pwm_frames
    msg.header = imus[-1].header
    cmd.publish(msg)
    assert env.spin_until(lambda: board.stats.pwm_frames > before, 5.0)
    expected = motor_map.torque_to_pwm(0.5, (0.0, 0.0), motor_map.MotorParams())
    assert board.pwm == expected
    assert motor_map.pwm_to_torque(board.pwm, (0.0, 0.0), board.motor, False) == pytest.approx(
        0.5, abs=2.0 / 235)
    stats = bridge.link_statistics()
    assert stats['unmatched_commands'] == 0 and stats['commands'] == 1
    assert (stats['last_pwm_left'], stats['last_pwm_right']) == expected  # /diagnostics readout
    # Host watchdog: no further command -> PWM 0 sent after command_timeout_s (1 s). The motors
    # are off either way: PWM 0 reached the board, or (seen once on a loaded CI host: the board
    # thread stalled 0.3 s, the link dropped just as PWM 0 went out) the bridge reconnected and
    # the board came back disarmed.
    assert env.spin_until(lambda: bridge.link_statistics()['stale_command_stops'] == 1, 5.0)
    assert env.spin_until(lambda: board.pwm == (0, 0) or not board.armed, 5.0)
    stopped = bridge.link_statistics()
    assert stopped['stale_command_stops'] == 1
    assert (stopped['last_pwm_left'], stopped['last_pwm_right']) == (0, 0)
    assert stats['crc_errors'] == 0 and stats['dropped_seq'] == 0


def test_yaw_torque_splits_the_pwm_and_non_finite_is_rejected(env: Env) -> None:
    board = start_board(env, release_after=10**9)  # held: wheel speeds 0, a still sample
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, command_timeout_s=1.0, hold_after_s=0.0)))
    probe, imus, cmd = command_probe(env)
    arm(env, probe, bridge)
    msg = WrenchStamped()
    for bad in (math.nan, math.inf):
        msg.header = imus[-1].header
        msg.wrench.torque.y, msg.wrench.torque.z = 0.5, bad
        cmd.publish(msg)
    assert env.spin_until(lambda: bridge.link_statistics()['non_finite_commands'] == 2, 5.0)
    assert board.stats.pwm_frames == 0 and bridge.link_statistics()['commands'] == 0
    # torque.z = tau_R - tau_L: the right wheel gets more PWM (a left turn).
    before = board.stats.pwm_frames
    msg.header = imus[-1].header
    msg.wrench.torque.y, msg.wrench.torque.z = 0.5, 0.4
    cmd.publish(msg)
    assert env.spin_until(lambda: board.stats.pwm_frames > before, 5.0)
    params = motor_map.MotorParams()
    assert board.pwm == motor_map.torques_to_pwm(0.5, 0.4, (0.0, 0.0), params)
    assert board.pwm[1] > board.pwm[0] > 0
    total, yaw = motor_map.pwm_to_torques(board.pwm, (0.0, 0.0), board.motor, False)
    assert total == pytest.approx(0.5, abs=2.0 / 235) and yaw == pytest.approx(0.4, abs=2.0 / 235)
    stats = bridge.link_statistics()
    assert (stats['last_pwm_left'], stats['last_pwm_right']) == board.pwm


def test_yaw_torque_turns_the_board_plant_and_the_encoders_show_it(env: Env) -> None:
    """Whole serial path: torque.z -> PWM pair -> board motors -> turning plant -> encoders."""
    from balancebot_control.lqr import design_lqr

    scenario = load_scenario('case1', {'duration_s': 10.0, 'disturbances': []})
    board = start_board(env, scenario, mode='lockstep', release_after=5)
    env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, auto_arm=True, stamp_source='board', command_timeout_s=1.0)))
    probe = env.add(Node('probe', context=env.context))
    gain = design_lqr(board.scenario)
    joints: list[JointState] = []
    cmd = probe.create_publisher(WrenchStamped, 'wheel_torque_cmd', 10)

    def answer(msg: Imu) -> None:
        # Balance on the true state (the controller is not under test), turn with torque.z.
        out = WrenchStamped()
        out.header = msg.header
        out.wrench.torque.y = float(np.clip(-gain @ board.sim.state, -2.0, 2.0))
        out.wrench.torque.z = 0.005
        cmd.publish(out)

    probe.create_subscription(Imu, 'imu/data_raw', answer, qos_profile_sensor_data)
    probe.create_subscription(JointState, 'joint_states', joints.append, qos_profile_sensor_data)
    assert env.spin_until(lambda: board.k >= 150, 60.0), f'board stuck at k={board.k}'
    assert board.fall_k is None
    assert board.sim.yaw_rate_radps > 0.5 and board.sim.yaw_rad > 0.0   # a left turn
    assert np.all(np.array(board.yaw_torque_log[-100:]) > 0.0)
    # The right wheel runs ahead of the left one in the bridge's joint_states ...
    last = joints[-1]
    assert last.position[1] > last.position[0]
    # ... by the yaw: r (phi_R - phi_L) / D within a count per wheel of the true heading (the
    # last joint_states may be one sample older than the board's state).
    r, d = scenario.plant.wheel_radius_m, scenario.plant.wheel_base_m
    yaw_enc = r * (last.position[1] - last.position[0]) / d
    count = 2 * math.pi / scenario.sensors.encoder_counts_per_rev
    lag = board.sim.yaw_rate_radps * TS
    assert abs(yaw_enc - board.sim.yaw_rad) <= 2 * count * r / d + lag
    print(f'yaw {board.sim.yaw_rad:.3f} rad (encoders {yaw_enc:.3f}), yaw rate '
          f'{board.sim.yaw_rate_radps:.3f} rad/s after {board.k} periods')


def test_estop_topic_and_service_disarm(env: Env) -> None:
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, command_timeout_s=1.0)))
    probe = env.add(Node('probe', context=env.context))
    imus: list[Imu] = []
    probe.create_subscription(Imu, 'imu/data_raw', imus.append, qos_profile_sensor_data)
    cmd = probe.create_publisher(WrenchStamped, 'wheel_torque_cmd', 10)
    estop = probe.create_publisher(Empty, 'estop', 10)
    assert env.spin_until(lambda: len(imus) >= 5, 10.0)
    for how in ('topic', 'service'):
        arm(env, probe, bridge)
        msg = WrenchStamped()
        msg.header = imus[-1].header
        msg.wrench.torque.y = 0.8
        cmd.publish(msg)
        assert env.spin_until(lambda: board.applied_pwm != (0, 0), 5.0)
        if how == 'topic':
            estop.publish(Empty())
        else:
            assert call(env, probe, Trigger, 'serial_bridge/estop', Trigger.Request()).success
        # The board disarms on the frame's arrival: motors off, PWM ignored from then on.
        assert env.spin_until(lambda: not board.armed, 5.0)
        assert board.applied_pwm == (0, 0)
        assert env.spin_until(lambda: board.hold_state.mode == p.Mode.DISARMED, 5.0)
        sent = board.stats.pwm_frames
        msg.header = imus[-1].header
        cmd.publish(msg)
        env.spin_for(0.3)
        assert board.stats.pwm_frames == sent and board.applied_pwm == (0, 0)
    stats = bridge.link_statistics()
    assert stats['estops'] == 2 and stats['board_armed'] == 0 and stats['arm_requested'] == 0
    assert board.stats.disarms == 2 and board.stats.arms == 2


def test_the_boards_fall_cutoff_disarms_until_the_next_arm(env: Env) -> None:
    """The board clears TILT below half the limit (a robot lifted up); the bridge does not."""
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, hold_after_s=0.0, command_timeout_s=5.0)))
    probe, imus, cmd = command_probe(env)
    arm(env, probe, bridge)
    board.release()                   # no command: the robot falls from case1's 8 deg
    assert env.spin_until(lambda: board.faults & p.Fault.TILT, 20.0)
    assert env.spin_until(lambda: not board.armed, 5.0)
    stats = bridge.link_statistics()
    assert stats['tilt_disarms'] == 1 and stats['arm_requested'] == 0
    sent = board.stats.pwm_frames
    msg = WrenchStamped()
    msg.header = imus[-1].header
    msg.wrench.torque.y = 0.8
    cmd.publish(msg)                  # the host keeps commanding: nothing reaches the motors
    env.spin_for(0.3)
    assert board.stats.pwm_frames == sent and board.applied_pwm == (0, 0)
    # An explicit ~/arm while it lies there is the operator's: accepted, and the board's own
    # cutoff keeps the motors off while it is tilted.
    arm(env, probe, bridge)
    msg.header = imus[-1].header
    cmd.publish(msg)
    env.spin_for(0.3)
    assert board.armed and board.faults & p.Fault.TILT and board.applied_pwm == (0, 0)
    assert bridge.link_statistics()['tilt_disarms'] == 1


def test_a_failed_arm_does_not_arm_later(env: Env) -> None:
    """ARMED not seen within 0.5 s: ~/arm reports failure and the board stays disarmed."""
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board)))
    probe = env.add(Node('probe', context=env.context))
    assert env.spin_until(lambda: bridge.link_statistics()['hold_configured'] == 1, 10.0)
    send, lost = bridge._link.send, []

    def lose_first_arm(payload: p.Payload) -> int | None:
        if isinstance(payload, p.ArmFrame) and payload.arm and not lost:
            lost.append(payload)   # the ARM 1 is lost on the wire
            return 0
        return send(payload)

    bridge._link.send = lose_first_arm
    ok, message = bridge.arm(True)
    assert not ok and lost, message
    env.spin_for(1.0)   # ten heartbeat periods: a pending ARM 1 would be repeated by now
    assert not board.armed and board.stats.arms == 0
    assert bridge.link_statistics()['arm_requested'] == 0
    arm(env, probe, bridge)   # the operator's retry arms
    assert board.armed and board.stats.arms == 1


@pytest.mark.parametrize('how', ['rewind', 'reboot'])
def test_commands_pass_after_the_board_clock_restarts(env: Env, how: str) -> None:
    """stamp_source board: commands still reach the board after its time restarts near 0.

    A reboot (HELLO), or a bare rewind of the sample stamps. A command older than one already
    sent is dropped and counted (old_stamp_commands).
    """
    board = start_board(env, release_after=10**9)
    # A reconnect also restarts the stamps: link timeout 2 s, none spurious on a loaded host.
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, stamp_source='board', link_timeout_s=2.0)))
    probe, imus, cmd = command_probe(env)
    arm(env, probe, bridge)
    env.spin_for(2.0)   # board time >= 2 s: the restarted stamps are all older

    def command(header: Any) -> int:
        """Publish a command answering ``header``; the board's PWM frame count before."""
        msg = WrenchStamped()
        msg.header = header
        msg.wrench.torque.y = 0.3
        before = board.stats.pwm_frames
        cmd.publish(msg)
        return before

    before = command(imus[-1].header)
    assert env.spin_until(lambda: board.stats.pwm_frames > before, 5.0)
    old = imus[-5].header
    before = command(old)
    assert env.spin_until(lambda: bridge.link_statistics()['old_stamp_commands'] == 1, 5.0), (
        bridge.link_statistics())
    assert board.stats.pwm_frames == before
    n = len(imus)
    with board._lock:
        board.hold_ticks = 0   # the board clock restarts near 0
        if how == 'reboot':    # ... with a reboot: disarmed, unconfigured, HELLO
            board._disarm()
            board.configured = False
    if how == 'reboot':
        assert env.spin_until(lambda: bridge.link_statistics()['board_resets'] == 1, 5.0)
        arm(env, probe, bridge)
    assert env.spin_until(lambda: len(imus) > n + 5, 5.0)
    header = imus[-1].header
    assert _stamp_s(header) < _stamp_s(old)
    before = command(header)
    assert env.spin_until(lambda: board.stats.pwm_frames > before, 5.0)
    assert bridge.link_statistics()['old_stamp_commands'] == 1


def _streams(env: Env, bridge: SerialBridgeNode, frames: int = 20) -> bool:
    """True when ``frames`` more SENSOR frames reach the bridge within 5 s."""
    n = bridge.link_statistics()['sensor_frames']
    return env.spin_until(lambda: bridge.link_statistics()['sensor_frames'] >= n + frames, 5.0)


def test_unknown_ack_result_codes_do_not_stop_the_link(env: Env) -> None:
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board)))
    assert env.spin_until(lambda: bridge.link_statistics()['hold_configured'] == 1, 10.0)
    with board._lock:   # result codes no AckResult knows (a newer firmware)
        board._send(p.ConfigAckFrame(0, 200, board.config))
        board._send(p.HoldAckFrame(0, 201, board.hold_config))
    assert _streams(env, bridge)
    stats = bridge.link_statistics()
    assert stats['connected'] == 1 and stats['frame_handler_errors'] == 0


@pytest.mark.parametrize('link_process', [True, False], ids=['link_process', 'link_thread'])
def test_a_failing_frame_handler_is_counted_and_the_link_keeps_reading(
        env: Env, link_process: bool) -> None:
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board, link_process=link_process)))
    assert _streams(env, bridge)
    handler, failed = bridge._link.on_frame, []

    def fail_once(frame: p.Frame, t_rx: float) -> None:
        if not failed:
            failed.append(frame)
            raise RuntimeError('handler bug')
        handler(frame, t_rx)

    bridge._link.on_frame = fail_once
    assert env.spin_until(lambda: bool(failed), 5.0)
    assert _streams(env, bridge)
    stats = bridge.link_statistics()
    assert stats['connected'] == 1 and stats['frame_handler_errors'] == 1


def _stamp_s(header: Any) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_arm_racing_a_disconnect_does_not_arm(env: Env) -> None:
    """~/arm while the link drops: arm() decides under the bridge lock, after the disconnect."""
    board = start_board(env, release_after=10**9)
    bridge = env.add(SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(
        board)))
    assert env.spin_until(lambda: bridge.link_statistics()['hold_configured'] == 1, 10.0)
    results: list[tuple[bool, str]] = []
    caller = threading.Thread(target=lambda: results.append(bridge.arm(True)))
    with bridge._lock:   # _on_disconnect in its critical section, on the link's thread
        caller.start()
        time.sleep(0.2)
        bridge._configured = bridge._hold_acked = bridge._arm_wanted = False
        bridge._board_armed.clear()
    caller.join(timeout=5.0)
    assert results and not results[0][0], results
    assert board.stats.arms == 0 and bridge.link_statistics()['arm_requested'] == 0


def _lqr_graph(env: Env, board: SimBoard, **bridge_extra: Any) -> SerialBridgeNode:
    """imu_filter + classical LQR of balancebot_bringup's graph, in this executor."""
    graph = pytest.importorskip('balancebot_bringup.graph')
    runners = pytest.importorskip('balancebot_bringup.runners')
    specs = graph.build_graph(graph.GraphConfig(
        source='serial', mode='realtime', controller='lqr', port=board.port,
        overrides={'serial_bridge': {q.name: q.value for q in bridge_params(board,
                                                                            **bridge_extra)}}))
    env.runner = runners.OneProcessRunner(specs).start(env.context, env.executor)
    return env.runner.nodes['serial_bridge']


def _periods_driven_after_last_command(board: SimBoard, t_last: float,
                                       t_until: float = math.inf) -> int:
    """Board periods in ``(t_last, t_until)`` that still applied a non-zero PWM (wall, s)."""
    return sum(1 for t, pwm in zip(board.tick_wall, board.applied_pwm_log, strict=False)
               if t_last < t < t_until and pwm != (0, 0))


@pytest.mark.slow
@pytest.mark.parametrize('how', ['unplug', 'silence'])
def test_link_cut_board_watchdog_and_reconnect(env: Env, how: str) -> None:
    scenario = load_scenario('case1', {'duration_s': 60.0})
    board = start_board(env, scenario)
    # Hold mode off: this is the watchdog path (100 ms); the hold path is the fault bench's.
    bridge = _lqr_graph(env, board, hold_after_s=0.0)
    probe = env.add(Node('probe', context=env.context))
    arm(env, probe, bridge)
    # A spurious stale-link timeout on a loaded host (0.3 s here) reconnects the link, which
    # comes back disarmed: re-arm until the episode runs (counted, printed).
    rearms = 0
    end = time.monotonic() + 60.0
    while board.k < 150 and time.monotonic() < end:
        env.spin_for(0.2)
        if not board.armed and bridge.link_statistics()['hold_configured'] == 1:
            arm(env, probe, bridge)
            rearms += 1
    assert board.k >= 150, f'board stuck at k={board.k} ({rearms} re-arms)'
    print(f'{how}: {rearms} re-arm(s) before the cut (spurious reconnects under load)')
    pwm_before = board.stats.pwm_frames
    # Trips before the cut (a host pause of > 100 ms while the graph starts) are not this one.
    trips_before = len(board.stats.watchdog_events)
    t_cut = time.monotonic()
    if how == 'unplug':
        board.unplug()
    else:
        board.cut(1.0)
    env.spin_for(1.0)
    # The link is back from here on (commands drive the motors again): the window ends here.
    t_back = time.monotonic() if how == 'unplug' else t_cut + 1.0
    if how == 'unplug':
        board.replug()
    # The board stopped the motors by itself within its watchdog time (100 ms): no period that
    # started more than 100 ms after the last valid command, and before the link came back, was
    # driven.
    assert len(board.stats.watchdog_events) > trips_before
    t_last, t_off = board.stats.watchdog_events[trips_before]
    assert t_cut - 1.0 <= t_last <= t_cut + 0.05
    assert t_back - (t_last + 0.1 + TS) > 0.5  # the outage window checked below is not empty
    assert _periods_driven_after_last_command(board, t_last + 0.1 + TS, t_back) == 0
    # The bridge notices (error or stale link), reconnects and configures the board again,
    # which comes back disarmed; re-armed, the commands drive the motors again.
    assert env.spin_until(lambda: bridge.link_statistics()['connects'] >= 2
                          and bridge.link_statistics()['hold_configured'] == 1, 20.0)
    assert not board.armed and bridge.link_statistics()['arm_requested'] == 0
    # The robot fell during the outage (motors off); the CONFIG restarted the board's tilt
    # filter, whose TILT comes back within ~1 s. Re-armed before that, the rising TILT would
    # be a fall while armed and the bridge would disarm (its fall latch): re-arm after it.
    env.spin_until(lambda: board.faults & p.Fault.TILT, 3.0)
    arm(env, probe, bridge)
    assert env.spin_until(lambda: board.stats.pwm_frames > pwm_before + 20, 20.0), (
        bridge.link_statistics(), board.stats)
    stats = bridge.link_statistics()
    print(f'{how}: watchdog off after {1e3 * (t_off - t_last):.1f} ms (limit 100 ms + one '
          f'{1e3 * TS:.0f} ms period), reconnects {stats["connects"] - 1}, '
          f'disconnects {stats["disconnects"]}, stale timeouts {stats["stale_link_timeouts"]}')
    assert stats['disconnects'] >= 1
    if how == 'silence':
        assert stats['stale_link_timeouts'] >= 1
    assert board.configured


def _driving_bridge(env: Env) -> tuple[SimBoard, SerialBridgeNode]:
    """A held board, armed, driven at PWM < 0; the bridge is NOT destroyed by the fixture."""
    board = start_board(env, release_after=10**9)
    bridge = SerialBridgeNode(context=env.context, parameter_overrides=bridge_params(board))
    env.executor.add_node(bridge)
    probe, imus, cmd = command_probe(env)
    arm(env, probe, bridge)
    msg = WrenchStamped()
    msg.header = imus[-1].header
    msg.wrench.torque.y = -0.8
    cmd.publish(msg)
    assert env.spin_until(lambda: board.pwm[0] < 0, 5.0)
    return board, bridge


def test_shutdown_sends_stop(env: Env) -> None:
    board, bridge = _driving_bridge(env)
    env.executor.remove_node(bridge)
    bridge.destroy_node()
    deadline = time.monotonic() + 2.0
    while board.pwm != (0, 0) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert board.pwm == (0, 0) or not board.armed
    assert not board.armed and board.applied_pwm == (0, 0)


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_signal_to_the_link_process_still_stops_the_board(env: Env, sig: str) -> None:
    """A signal to the link child: the board is disarmed anyway, well within its hold timeout.

    A terminal Ctrl-C reaches the child too (SIGINT): it must leave the link to the node, whose
    shutdown then still disarms the board; SIGTERM ends the child, which disarms first.
    """
    board, bridge = _driving_bridge(env)
    pid = bridge.link_statistics()['link_process_pid']
    assert pid > 0
    os.kill(pid, getattr(signal, sig))
    if sig == 'SIGINT':
        time.sleep(0.3)   # the child has handled the signal; then the node shuts down
        env.executor.remove_node(bridge)
        bridge.destroy_node()
    # Well within hold_timeout_s (1.5 s): the board got ARM 0 (counted), not its hold timeout.
    deadline = time.monotonic() + 1.0
    while board.armed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not board.armed and board.stats.disarms == 1 and board.applied_pwm == (0, 0)
    if sig == 'SIGTERM':
        env.executor.remove_node(bridge)
        bridge.destroy_node()


def test_bad_parameters_are_rejected(env: Env) -> None:
    with pytest.raises(ValueError, match='gyro_range_dps must be one of'):
        SerialBridgeNode(context=env.context, parameter_overrides=[
            Parameter('port', value='/nonexistent'), Parameter('gyro_range_dps', value=300)])
    with pytest.raises(ValueError, match='imu_axis_map must be a signed permutation'):
        SerialBridgeNode(context=env.context, parameter_overrides=[
            Parameter('port', value='/nonexistent'), Parameter('imu_axis_map', value=[1, 1, 3])])
