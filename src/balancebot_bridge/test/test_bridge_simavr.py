"""The compiled firmware itself in simavr (ATmega2560, UART0 on a pty, a minimal MPU6050 model).

Checks the real binary's protocol (HELLO, CONFIG/ACK, heartbeat echo, rx error counting), the
motor outputs on the L298N direction pins, the board watchdog (motors off 100 ms after the last
valid PWM frame) and the tilt failsafe. FAILS in CI when simavr or the AVR toolchain is missing,
skips locally with the reason.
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
                    str(exe), '-lsimavr', '-lsimavrparts', '-lpthread', '-lutil'],
                   check=True, capture_output=True, timeout=120)
    return exe, next((tmp / 'fw').glob('*.elf'))


class Session:
    """One simavr run: the pty client, decoded frames with host times, the pin log."""

    def __init__(self, exe: Path, elf: Path, seconds: float, tilt_at: float | None = None):
        env = dict(os.environ)
        if tilt_at is not None:
            env['BB_SIMAVR_TILT_AT'] = str(tilt_at)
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


def _configure(s: Session) -> None:
    while not s.of(p.HelloFrame):
        s.pump()
    s.send(p.ConfigFrame(accel_range_g=4, gyro_range_dps=500))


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
    s = Session(*simavr, seconds=2.6, tilt_at=1.2)
    _configure(s)
    while s.proc.poll() is None and time.monotonic() - s.t0 < 2.5:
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
