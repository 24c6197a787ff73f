"""Shared protocol test vectors (``firmware/test/vectors.txt``), read by pytest and the C harness.

The file is generated once by ``python -m balancebot_bridge.vectors --write`` and then kept under
version control: both codecs are tested against the frozen text, so an accidental change of the
wire format in either codec fails its test. Line kinds (space separated, hex in lower case)::

    crc <data hex> <crc16 hex>
    cobs <raw hex> <encoded hex>
    frame <type> <seq> <comma-separated fields in wire order> <raw hex> <wire hex incl. 00>
    bad <expected result> <wire hex without the delimiter>
    config <comma-separated ConfigFrame fields> <expected AckResult value>
    holdcfg <comma-separated HoldConfigFrame fields> <expected AckResult value>
    holdseq <name> <HoldConfigFrame fields>      (starts a hold sequence: fresh HoldState)
    hold <inputs> <outputs>                       (one tick of balancebot_bridge.hold.step)

``hold`` inputs: armed, tilt_fault, have_cmd, cmd_age_ms, cmd_l, cmd_r, tilt (urad), rate
(urad/s), wheel rate (milli-counts/s), watchdog_ms; outputs: pwm_l, pwm_r, mode, entries,
handbacks, timeouts. The C side compares the PWM within one count (float32 duty on the AVR)
and the mode and counters exactly.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from cobs import cobs

from balancebot_bridge import hold
from balancebot_bridge import protocol as p

VECTORS_PATH = Path(__file__).resolve().parents[1] / 'firmware' / 'test' / 'vectors.txt'
RESULT_NAMES = ('OK', 'COBS', 'LENGTH', 'CRC', 'VERSION', 'TYPE')


def _frames() -> list[tuple[int, p.Payload]]:
    return [
        (0, p.SensorFrame(0, (0, 0, 0), (0, 0, 0), (0, 0))),
        (1, p.SensorFrame(10000, (-1234, 56, 16384), (-32768, 32767, -1), (123456, -98765),
                          p.Status.MOTORS_ENABLED | p.Status.IMU_OK, p.Fault.TILT, 65535, 7)),
        (65535, p.SensorFrame(0xFFFFFFFF, (256, -256, 1), (0, 256, 512), (-1, 2**31 - 1),
                              0xFF, 0xFF, 0, 0)),
        (42, p.PwmFrame(255, -255, 41)),
        (0x0100, p.PwmFrame(0, 0, 0)),
        (7, p.PwmFrame(-37, 128, 0x00FF)),
        (3, p.HeartbeatFrame(0xDEADBEEF)),
        (4, p.HeartbeatEchoFrame(0x00000000, 123456789)),
        (5, p.ConfigFrame()),
        (6, p.ConfigFrame(200, 16, 2000, 1000, 9000, 6)),
        (7, p.ConfigAckFrame(5, p.AckResult.OK, p.ConfigFrame())),
        (8, p.ConfigAckFrame(6, p.AckResult.BAD_GYRO_RANGE, p.ConfigFrame(100, 2, 300, 100,
                                                                           4500, 3))),
        (9, p.FaultFrame(p.Fault.WATCHDOG | p.Fault.TILT, p.Fault.TILT, 2_000_000)),
        (10, p.HelloFrame(0x02, 0x0102)),
        (11, p.SensorFrame(20000, (1, 2, 3), (4, 5, 6), (7, 8), p.Status.ARMED | p.Status.HOLD,
                           0, 9, 10, p.Mode.HOLD, 65535, 300)),
        (12, p.ArmFrame(1)),
        (13, p.ArmFrame(0)),
        (14, p.HoldConfigFrame(3_100_000, 260_000, -12, 25, 1500, 5, 20)),
        (15, p.HoldConfigFrame(-2**31, 2**31 - 1, 0, 0, 0, 255, 255)),
        (16, p.HoldAckFrame(14, p.AckResult.OK, p.HoldConfigFrame(3_100_000, 260_000, -12, 25,
                                                                  1500, 5, 20))),
        (17, p.HoldAckFrame(15, p.AckResult.BAD_HOLD_GAIN, p.HoldConfigFrame())),
    ]


def _bad() -> list[tuple[str, bytes]]:
    good = p.encode(p.PwmFrame(10, -10, 3), 9)[:-1]
    raw = p.pack_raw(p.PwmFrame(10, -10, 3), 9)
    flipped = bytearray(raw)
    flipped[5] ^= 0x01
    wrong_version = bytearray(raw[:-2])
    wrong_version[0] = 1   # the previous protocol version
    wrong_type = bytearray(raw[:-2])
    wrong_type[1] = 0x7E
    short_pwm = bytearray(raw[:-4])
    short_pwm[1] = p.FrameType.PWM

    def seal(body: bytes) -> bytes:
        return cobs.encode(body + p.CRC.pack(p.crc16_ccitt_false(body)))

    return [
        ('CRC', cobs.encode(bytes(flipped))),
        ('CRC', good[:-1] + bytes([good[-1] ^ 0x80])),
        ('COBS', bytes([0x05, 0x01, 0x02])),          # code points past the end
        ('LENGTH', cobs.encode(b'\x01\x11\x00')),      # shorter than header + CRC
        ('LENGTH', seal(b'')),                          # only a CRC
        ('VERSION', seal(bytes(wrong_version))),
        ('TYPE', seal(bytes(wrong_type))),
        ('LENGTH', seal(bytes(short_pwm))),             # valid CRC, payload too short for PWM
        ('LENGTH', seal(raw[:-2] + b'\x00')),           # valid CRC, one byte too long
    ]


def _configs() -> list[p.ConfigFrame]:
    return [p.ConfigFrame(), p.ConfigFrame(rate_hz=60), p.ConfigFrame(accel_range_g=3),
            p.ConfigFrame(gyro_range_dps=300), p.ConfigFrame(watchdog_ms=5),
            p.ConfigFrame(watchdog_ms=1001), p.ConfigFrame(fall_limit_cdeg=499),
            p.ConfigFrame(dlpf=7), p.ConfigFrame(50, 4, 500, 10, 500, 0)]


HOLD_CFG = p.HoldConfigFrame(3_100_000, 260_000, 12, 25, 1500, 5, 20)


def _hold_configs() -> list[p.HoldConfigFrame]:
    c = HOLD_CFG
    r = dataclasses.replace
    return [c, r(c, after_ms=0), r(c, after_ms=9), r(c, after_ms=1500), r(c, timeout_ms=5001),
            r(c, after_ms=10, timeout_ms=11), r(c, handback_ticks=51), r(c, dead_zone=201),
            r(c, k_tilt=p.HOLD_GAIN_MAX), r(c, k_tilt=p.HOLD_GAIN_MAX + 1),
            r(c, k_rate=-p.HOLD_GAIN_MAX - 1), r(c, k_wheel=p.HOLD_GAIN_MAX + 1)]


def _scripted() -> list[tuple[str, p.HoldConfigFrame, list[tuple[int, ...]]]]:
    """Scripted hold sequences: (name, config, inputs).

    Inputs per tick: armed, tilt_fault, have_cmd, age_ms, l, r, urad, urad/s, mcps, watchdog_ms.
    """
    c = HOLD_CFG
    fresh = [(1, 0, 1, 0, 50 + i, 40 - i, 10_000 * i, -5_000 * i, 1000 * i, 100)
             for i in range(3)]
    starve = [(1, 0, 1, 10 * (i + 1), 52, 38, 20_000 - 9_000 * i, 150_000 - 40_000 * i,
               -30_000 * i, 100) for i in range(8)]
    boot = [(0, 0, 0, 0, 0, 0, 0, 0, 0, 100), (0, 0, 1, 0, 99, 99, 0, 0, 0, 100),
            (1, 0, 0, 0, 0, 0, 0, 0, 0, 100), *fresh]
    handback = [*fresh, *starve, *[(1, 0, 1, 0, -60, 70, 0, 0, 0, 100)] * 7, *starve[:5],
                (1, 0, 1, 0, 10, 10, 0, 0, 0, 100), *starve[:4]]
    timeout = [*fresh, *[(1, 0, 1, a, 52, 38, 1000, 0, 0, 100) for a in (30, 700, 1500, 1501,
                                                                         1600)],
               (1, 0, 1, 0, 5, 5, 0, 0, 0, 100)]
    events = [*fresh, *starve[:3], (1, 1, 1, 40, 52, 38, 900_000, 0, 0, 100),
              (1, 0, 1, 50, 52, 38, 30_000, 0, 0, 100), (0, 0, 1, 60, 52, 38, 0, 0, 0, 100),
              (1, 0, 0, 0, 0, 0, 0, 0, 0, 100)]
    saturate = [*fresh, *[(1, 0, 1, 40, 0, 0, t, 0, 0, 100)
                          for t in (2_000_000, -2_000_000, 1, -1, 0, 100, 40_000, -40_000)]]
    off = [*fresh, *[(1, 0, 1, a, 52, 38, 1000, 0, 0, wd) for a, wd in ((30, 100), (100, 100),
                                                                       (101, 100), (5, 100),
                                                                       (30, 20))]]
    rng = np.random.default_rng(11)
    rand = []
    age = 0
    for _ in range(300):
        age = 0 if rng.random() < 0.55 else age + 10 * int(rng.integers(1, 40))
        rand.append((int(rng.random() < 0.97), int(rng.random() < 0.03), int(rng.random() < 0.98),
                     age, int(rng.integers(-255, 256)), int(rng.integers(-255, 256)),
                     int(rng.integers(-600_000, 600_001)),
                     int(rng.integers(-3_000_000, 3_000_001)),
                     int(rng.integers(-5_000_000, 5_000_001)), 100))
    return [('boot', c, boot), ('handback', c, handback), ('timeout', c, timeout),
            ('events', c, events), ('saturate', c, saturate), ('hold_off', dataclasses.replace(
                c, after_ms=0), off), ('no_blend', dataclasses.replace(c, handback_ticks=0),
                                       handback), ('random', c, rand)]


def hold_lines() -> list[str]:
    """The holdseq/hold lines: every scripted sequence run through the Python state machine."""
    lines = []
    for name, cfg, inputs in _scripted():
        lines.append(f'holdseq {name} {",".join(str(v) for v in cfg.fields())}')
        st = hold.HoldState()
        for v in inputs:
            inp = hold.HoldInput(bool(v[0]), bool(v[1]), bool(v[2]), v[3], (v[4], v[5]),
                                 v[6] * 1e-6, v[7] * 1e-6, v[8] * 1e-3, v[9])
            out = hold.step(cfg, st, inp)
            res = (*out, int(st.mode), st.entries, st.handbacks, st.timeouts)
            lines.append(f'hold {",".join(str(x) for x in v)} {",".join(str(x) for x in res)}')
    return lines


def generate() -> str:
    """Text of the vectors file from the Python codec."""
    lines = ['# balancebot protocol v2 shared test vectors: generated by'
             ' `python -m balancebot_bridge.vectors --write`; see vectors.py for the format.']
    for data in (b'123456789', b'', b'\x00', b'\xff\xff\xff\xff', bytes(range(64))):
        lines.append(f'crc {data.hex() or "-"} {p.crc16_ccitt_false(data):04x}')
    for data in (b'\x00', b'\x00\x00', b'\x11\x22\x00\x33', b'\x11\x22\x33\x44',
                 bytes(range(1, 255)), bytes(range(1, 256)), bytes(range(0, 256))):
        lines.append(f'cobs {data.hex()} {cobs.encode(data).hex()}')
    for seq, payload in _frames():
        fields = ','.join(str(int(v)) for v in payload.fields())
        lines.append(f'frame {payload.TYPE.name} {seq} {fields} {p.pack_raw(payload, seq).hex()} '
                     f'{p.encode(payload, seq).hex()}')
    for name, wire in _bad():
        lines.append(f'bad {name} {wire.hex()}')
    for cfg in _configs():
        lines.append(f'config {",".join(str(v) for v in cfg.fields())} {int(cfg.check())}')
    for hcfg in _hold_configs():
        lines.append(f'holdcfg {",".join(str(v) for v in hcfg.fields())} {int(hcfg.check())}')
    lines += hold_lines()
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    """CLI: ``--write`` regenerates the file, ``--check`` compares it with the codec."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', action='store_true', help='rewrite vectors.txt')
    args = parser.parse_args(argv)
    text = generate()
    if args.write:
        VECTORS_PATH.write_text(text)
        print(f'wrote {VECTORS_PATH}')
        return 0
    same = VECTORS_PATH.read_text() == text
    print('vectors match' if same else 'vectors DIFFER from the codec')
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
