"""The compiled firmware itself in simavr (ATmega2560, UART0 on a pty, a minimal MPU6050 model).

Checks the real binary's protocol (HELLO, CONFIG/ACK, heartbeat echo, rx error counting), the
motor outputs on the L298N direction pins, arming (PWM ignored until ARM 1, ARM 0 cuts the motors
on arrival), the board watchdog (motors off 100 ms after the last valid PWM frame), the on-board
hold mode (engage, hand-back, timeout) and the tilt failsafe, and one end-to-end run of the
``serial_bridge`` node against the compiled firmware. FAILS in CI when simavr or the AVR
toolchain is missing, skips locally with the reason. Times asserted here are simulated (the AVR's
cycle counter), not wall-clock.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import serial
from balancebot_bringup.testing import require

from balancebot_bridge import protocol as p

FIRMWARE = Path(__file__).resolve().parents[1] / 'firmware'
LEFT_IN1, RIGHT_IN4 = 22, 25


@pytest.fixture(scope='module')
def simavr(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    have = shutil.which('avr-gcc') is not None and Path('/usr/share/arduino/Arduino.mk').exists()
    require(have, 'avr-gcc / arduino-mk not installed')
    require(Path('/usr/include/simavr/sim_avr.h').exists(), 'libsimavr-dev not installed')
    tmp = tmp_path_factory.mktemp('simavr')
    env = dict(os.environ, BB_FIRMWARE_BUILD_DIR=str(tmp / 'fw'))
    subprocess.run(['bash', str(FIRMWARE / 'build.sh')], check=True, capture_output=True,
                   timeout=300, env=env)
    exe = tmp / 'bb_simavr'
    subprocess.run(['gcc', '-std=gnu99', '-O2', '-Wall', '-Wextra', '-Werror',
                    '-I/usr/include/simavr', str(FIRMWARE / 'simavr' / 'bb_simavr.c'), '-o',
                    str(exe), '-lsimavr', '-lsimavrparts', '-lpthread', '-lutil', '-lm'],
                   check=True, capture_output=True, timeout=120)
    return exe, next((tmp / 'fw').glob('*.elf'))


class Session:
    """One simavr run: the pty client, decoded frames with host times, the pin log."""

    def __init__(self, exe: Path, elf: Path, seconds: float, tilt_at: float | None = None,
                 tilt_deg: float | None = None):
        env = dict(os.environ)
        if tilt_at is not None:
            env['BB_SIMAVR_TILT_AT'] = str(tilt_at)
        if tilt_deg is not None:
            env['BB_SIMAVR_TILT_DEG'] = str(tilt_deg)
        self.proc = subprocess.Popen([str(exe), str(elf), str(seconds)], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)
        line = ''
        while not line.startswith('PTY'):
            line = self.proc.stdout.readline()
            assert line, 'simavr exited before opening its pty'
        self.ser = serial.Serial(line.split()[1], 115200, timeout=0.005)
        self.dec = p.StreamDecoder()
        self.frames: list[p.Frame] = []
        self.seq = 0
        self.t0 = time.monotonic()

    def send(self, payload: p.Payload) -> None:
        self.ser.write(p.encode(payload, self.seq))
        self.seq += 1

    def pump(self) -> list[p.Frame]:
        try:
            data = self.ser.read(512)
        except serial.SerialException:  # simavr ended and closed its pty
            time.sleep(0.01)
            return []
        new = self.dec.feed(data)
        self.frames += new
        return new

    def finish(self) -> list[tuple[int, int, float]]:
        """Wait for simavr to end; the pin changes (pin, level, t_us)."""
        while self.proc.poll() is None:
            self.pump()
        out = self.proc.stdout.read()
        self.ser.close()
        assert 'DONE' in out and self.proc.returncode == 0, out
        return [(int(a), int(b), float(c)) for _, a, b, c in
                (ln.split() for ln in out.splitlines() if ln.startswith('PIN'))]

    def of(self, cls: type) -> list:
        return [f.payload for f in self.frames if isinstance(f.payload, cls)]


def _configure(s: Session, arm: bool = True, timeout_s: float = 60.0) -> None:
    """HELLO, then CONFIG (sent again every second until acknowledged), then ARM 1."""
    end = time.monotonic() + timeout_s
    while not s.of(p.HelloFrame):
        assert time.monotonic() < end, 'no HELLO from the firmware'
        s.pump()
    resend = 0.0
    while not s.of(p.ConfigAckFrame):
        assert time.monotonic() < end, 'the firmware never acknowledged CONFIG'
        if time.monotonic() >= resend:
            s.send(p.ConfigFrame(accel_range_g=4, gyro_range_dps=500))
            resend = time.monotonic() + 1.0
        s.pump()
    if arm:
        s.send(p.ArmFrame(1))


def _armed_since(s: Session) -> int:
    """Board time (us) of the first SENSOR frame with the ARMED bit."""
    return min(x.t_us for x in s.of(p.SensorFrame) if x.status & p.Status.ARMED)


def test_firmware_watchdog_in_simavr(simavr: tuple[Path, Path]) -> None:
    s = Session(*simavr, seconds=2.5)
    _configure(s)
    s.send(p.HeartbeatFrame(0xCAFE))
    s.ser.write(b'\x07\x01\x11\xff\xff\x00')  # a corrupted frame: counted, dropped
    n_cmd = 0
    while time.monotonic() - s.t0 < 1.2:
        s.pump()
        if time.monotonic() - s.t0 > 0.6:
            s.send(p.PwmFrame(120, -120, 0))
            n_cmd += 1
            time.sleep(0.01)
    last_seq = s.seq - 1
    pins = s.finish()
    acks = s.of(p.ConfigAckFrame)
    assert acks and acks[0].result == p.AckResult.OK and acks[0].config.accel_range_g == 4
    assert [e.token for e in s.of(p.HeartbeatEchoFrame)] == [0xCAFE]
    sensors = s.of(p.SensorFrame)
    assert sensors[-1].rx_errors == 1
    assert any(x.status & p.Status.MOTORS_ENABLED for x in sensors)
    # The last command arrived between the last frame without its seq and the first with it.
    before = max(x.t_us for x in sensors if x.last_cmd_seq != last_seq and x.t_us > 500_000)
    after = min(x.t_us for x in sensors if x.last_cmd_seq == last_seq)
    trips = [f for f in s.of(p.FaultFrame)
             if f.raised & p.Fault.WATCHDOG and f.t_us > after - 20_000]
    assert len(trips) == 1
    t_trip = trips[0].t_us
    print(f'simavr: {n_cmd} PWM frames, last one applied between t = {before / 1e3:.1f} and '
          f'{after / 1e3:.1f} ms, watchdog tripped at {t_trip / 1e3:.1f} ms')
    assert t_trip - after <= 100_000 + 2_000 and t_trip - before >= 100_000
    # L298N: IN1 (left forward) and IN4 (right reverse) went high, and low at the trip (< 1 ms).
    on = [(pin, t) for pin, level, t in pins if level == 1]
    assert {pin for pin, _ in on} == {LEFT_IN1, RIGHT_IN4}
    last_on = max(t for _, t in on)  # (a host stall > 100 ms may have tripped it before)
    off = [t for pin, level, t in pins if level == 0 and pin in (LEFT_IN1, RIGHT_IN4)
           and t > last_on]
    assert len(off) == 2 and all(abs(t - t_trip) < 1000 for t in off)


def _tilt_session(simavr: tuple[Path, Path]) -> tuple[list, list]:
    s = Session(*simavr, seconds=3.0, tilt_at=1.2)
    _configure(s)
    # Commands until the TILT fault came (simulated time lags the wall clock on a loaded host:
    # a fixed wall-clock window ended before the tilt in a run at load 7).
    while s.proc.poll() is None and not [f for f in s.of(p.FaultFrame) if f.raised & p.Fault.TILT]:
        s.pump()
        if time.monotonic() - s.t0 > 0.5:
            s.send(p.PwmFrame(80, 80, 0))
            time.sleep(0.01)
    pins = s.finish()
    return pins, s.of(p.FaultFrame)


def test_firmware_tilt_failsafe_in_simavr(simavr: tuple[Path, Path]) -> None:
    # A host stall > 100 ms on a loaded machine trips the board watchdog before the tilt: the
    # motors are then already off and the TILT cut-off is not observable in that run. Such a run
    # is inconclusive and repeated (at most 3 runs); the assertions hold for a conclusive one.
    for _ in range(3):
        pins, faults = _tilt_session(simavr)
        tilt = [f for f in faults if f.raised & p.Fault.TILT]
        assert len(tilt) == 1 and tilt[0].t_us > 1_200_000
        if not [f for f in faults if f.raised & p.Fault.WATCHDOG and f.t_us < tilt[0].t_us]:
            break
    else:
        pytest.fail('the board watchdog tripped before the tilt in 3 runs (host stalls)')
    # The motors ran on the commands before the tilt and are off from the TILT fault on.
    on = [t for pin, level, t in pins if level == 1 and pin == LEFT_IN1 and t < tilt[0].t_us]
    assert on
    off = [t for pin, level, t in pins if level == 0 and pin == LEFT_IN1 and t > on[-1]]
    assert off and abs(off[-1] - tilt[0].t_us) < 1000
    assert not [t for pin, level, t in pins if level == 1 and t > tilt[0].t_us]
    print(f'simavr: tilt 60 deg from 1200 ms, TILT fault and motors off at '
          f'{tilt[0].t_us / 1e3:.1f} ms (complementary filter lag)')


HOLD = p.HoldConfigFrame(6_215_000, 525_000, 67, 25, 400, 5, 20)   # the bridge's defaults, 0.4 s


def test_firmware_arming_and_estop_in_simavr(simavr: tuple[Path, Path]) -> None:
    s = Session(*simavr, seconds=2.0)
    _configure(s, arm=False)
    t_arm = t_estop = None
    while s.proc.poll() is None and time.monotonic() - s.t0 < 1.9:
        s.pump()
        t = time.monotonic() - s.t0
        if t > 0.8 and t_arm is None:
            s.send(p.ArmFrame(1))
            t_arm = t
        if t > 1.3 and t_estop is None:
            s.send(p.ArmFrame(0))
            t_estop = t
        s.send(p.PwmFrame(120, -120, 0))   # all along: ignored before ARM and after ARM 0
        time.sleep(0.01)
    pins = s.finish()
    sensors = s.of(p.SensorFrame)
    armed = [x for x in sensors if x.status & p.Status.ARMED]
    assert armed and sensors[0].mode == p.Mode.DISARMED
    t_armed = min(x.t_us for x in armed)
    t_disarmed = min(x.t_us for x in sensors if x.t_us > t_armed
                     and not x.status & p.Status.ARMED)
    on = [t for pin, level, t in pins if level == 1]
    assert on and min(on) >= t_armed - 10_000   # nothing drove the motors before arming
    assert any(x.mode == p.Mode.HOST and x.status & p.Status.MOTORS_ENABLED for x in armed)
    # ARM 0: the disarm raises WATCHDOG at once (a FAULT frame with the board time) and both
    # direction pins go low at that moment; nothing drives them after, though PWM kept coming.
    trip = [f.t_us for f in s.of(p.FaultFrame) if f.raised & p.Fault.WATCHDOG
            and t_armed < f.t_us <= t_disarmed]
    assert trip
    off = [t for pin, level, t in pins if level == 0 and pin in (LEFT_IN1, RIGHT_IN4)
           and t > t_armed]
    assert off and abs(min(t for t in off if t >= trip[-1] - 1000) - trip[-1]) < 1000
    assert not [t for pin, level, t in pins if level == 1 and t > trip[-1]]
    assert all(x.mode == p.Mode.DISARMED for x in sensors if x.t_us > t_disarmed)
    t_low = min(t for t in off if t >= trip[-1] - 1000)
    print(f'simavr: armed at {t_armed / 1e3:.1f} ms, ARM 0 -> motors off at '
          f'{trip[-1] / 1e3:.1f} ms (pins low {t_low / 1e3:.1f} ms)')


def test_firmware_hold_mode_in_simavr(simavr: tuple[Path, Path]) -> None:
    # Tilted 5 deg forward all along: the hold law drives both wheels forward (IN1, IN3 high).
    s = Session(*simavr, seconds=2.6, tilt_at=0.0, tilt_deg=5.0)
    _configure(s)
    s.send(HOLD)
    while s.proc.poll() is None and time.monotonic() - s.t0 < 2.5:
        s.pump()
        t = time.monotonic() - s.t0
        if 0.4 < t < 0.8 or 1.1 < t < 1.4:   # commands (PWM 0), a 0.3 s gap, commands, stop
            s.send(p.PwmFrame(0, 0, 0))
        time.sleep(0.01)
    pins = s.finish()
    acks = s.of(p.HoldAckFrame)
    assert acks and acks[0].result == p.AckResult.OK and acks[0].config == HOLD
    sensors = s.of(p.SensorFrame)
    hold = [x for x in sensors if x.mode == p.Mode.HOLD]
    assert hold and all(x.status & p.Status.HOLD for x in hold)
    assert any(x.mode == p.Mode.HANDBACK for x in sensors)
    last = sensors[-1]
    # At least the gap and the final stop engaged the hold (a host stall > 25 ms may add one),
    # every engagement but the last handed back; the last one timed out: motors off.
    assert last.hold_entries >= 2 and last.hold_handbacks == last.hold_entries - 1
    assert last.mode == p.Mode.IDLE and last.faults & p.Fault.WATCHDOG
    first_hold = min(x.t_us for x in hold)
    left_fwd = [t for pin, level, t in pins if pin == LEFT_IN1 and level == 1]
    assert any(abs(t - first_hold) < 10_000 for t in left_fwd)   # the law drove forward
    right_fwd = [t for pin, level, t in pins if pin == 24 and level == 1]
    assert right_fwd
    t_off = min(f.t_us for f in s.of(p.FaultFrame) if f.raised & p.Fault.WATCHDOG
                and f.t_us > first_hold)
    assert not [t for pin, level, t in pins if level == 1 and t > t_off + 1000]
    print(f'simavr hold: {last.hold_entries} engagements, {last.hold_handbacks} hand-backs, '
          f'{len(hold)} SENSOR frames in HOLD, motors off by the 0.4 s hold timeout at '
          f'{t_off / 1e3:.1f} ms')


def test_serial_bridge_node_against_the_firmware_in_simavr(simavr: tuple[Path, Path]) -> None:
    """End to end: serial_bridge (real rclpy) <-> pty <-> the compiled firmware in simavr."""
    rclpy = pytest.importorskip('rclpy')
    from balancebot_bridge.bridge_node import SerialBridgeNode
    from geometry_msgs.msg import WrenchStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Empty
    from std_srvs.srv import SetBool

    exe, elf = simavr
    # reset_wait_s 5: a pty has no DTR reset, the link waits for the firmware's periodic HELLO
    # (every 0.5 s of simulated time, which lags the wall clock on a loaded host).
    proc = subprocess.Popen([str(exe), str(elf), '12'], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    line = ''
    while not line.startswith('PTY'):
        line = proc.stdout.readline()
        assert line, 'simavr exited before opening its pty'
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        bridge = SerialBridgeNode(context=context, parameter_overrides=[
            Parameter('port', value=line.split()[1]), Parameter('reset_wait_s', value=5.0),
            Parameter('link_timeout_s', value=1.0), Parameter('diagnostics_period_s', value=0.5),
            Parameter('command_timeout_s', value=1.0)])
        probe = Node('probe', context=context)
        nodes += [bridge, probe]
        for n in nodes:
            executor.add_node(n)
        imus: list[Imu] = []
        probe.create_subscription(Imu, 'imu/data_raw', imus.append, qos_profile_sensor_data)
        cmd = probe.create_publisher(WrenchStamped, 'wheel_torque_cmd', 10)
        estop = probe.create_publisher(Empty, 'estop', 10)

        def spin_until(done, timeout_s: float) -> bool:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and not done():
                executor.spin_once(timeout_sec=0.02)
            return done()

        assert spin_until(lambda: bridge.link_statistics()['hold_configured'] == 1
                          and len(imus) >= 10, 20.0), bridge.link_statistics()
        stats = bridge.link_statistics()
        assert stats['configured'] == 1 and stats['firmware_version'] == 0x0200
        # The port opens mid-stream (the firmware sends HELLO before anyone listens): at most the
        # one partial frame before the first delimiter fails its CRC (measured: 0 or 1, before
        # CONFIG, in 9 fresh-clone runs). After the configuration the link must be clean.
        crc_at_config = stats['crc_errors']
        assert crc_at_config <= 1, stats
        assert stats['board_armed'] == 0 and stats['board_mode'] == 'DISARMED'
        # The MPU6050 model reads 1 g on +z (8192 counts at +-4 g), still.
        m = imus[-1]
        assert m.linear_acceleration.z == pytest.approx(9.80665, abs=1e-6)
        assert m.linear_acceleration.x == 0.0 and m.angular_velocity.y == 0.0
        client = probe.create_client(SetBool, 'serial_bridge/arm')
        assert spin_until(client.service_is_ready, 10.0)
        future = client.call_async(SetBool.Request(data=True))
        assert spin_until(future.done, 10.0) and future.result().success, future.result()
        n_cmd = 0
        end = time.monotonic() + 0.6
        while time.monotonic() < end:   # answer every sample with +1 N*m (forward)
            count = len(imus)
            spin_until(lambda n=count: len(imus) > n, 0.1)
            msg = WrenchStamped()
            msg.header = imus[-1].header
            msg.wrench.torque.y = 1.0
            cmd.publish(msg)
            n_cmd += 1
        assert spin_until(lambda: bridge.link_statistics()['board_mode'] == 'HOST', 5.0)
        estop.publish(Empty())
        assert spin_until(lambda: bridge.link_statistics()['board_mode'] == 'DISARMED', 5.0)
        stats = bridge.link_statistics()
        assert stats['estops'] == 1 and stats['board_armed'] == 0
        assert stats['crc_errors'] == crc_at_config, stats
        assert stats['commands'] >= n_cmd // 2
        print(f'simavr e2e: {stats["sensor_frames"]} SENSOR frames, {stats["commands"]} '
              f'commands, rtt p50 {stats["rtt_ms_p50"]} ms, e-stop -> DISARMED')
    finally:
        for n in reversed(nodes):
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
        proc.kill()
        out = proc.communicate(timeout=10)[0]
    # The firmware drove both wheels forward (IN1 left, IN3 right) while armed and commanded.
    pins = [(int(a), int(b)) for _, a, b, _ in
            (ln.split() for ln in out.splitlines() if ln.startswith('PIN'))]
    assert (LEFT_IN1, 1) in pins and (24, 1) in pins
