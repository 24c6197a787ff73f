"""Firmware: the C protocol code on the host and the arduino-mk build of the sketch.

Host: gcc -Wall -Wextra -Werror, the shared vectors, a cross-check against the Python decoder.
Without a toolchain the tests FAIL in CI (CI=true) and skip locally with the reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from balancebot_bridge.vectors import VECTORS_PATH
from balancebot_bringup.testing import require

from balancebot_bridge import protocol as p

FIRMWARE = Path(__file__).resolve().parents[1] / 'firmware'


@pytest.fixture(scope='module')
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    require(shutil.which('gcc') is not None, 'host gcc not found')
    exe = tmp_path_factory.mktemp('bbproto') / 'test_bbproto'
    cmd = ['gcc', '-std=c99', '-O2', '-Wall', '-Wextra', '-Werror', '-pedantic', '-o', str(exe),
           str(FIRMWARE / 'test' / 'test_bbproto.c'),
           str(FIRMWARE / 'balancebot_fw' / 'bbproto.c'),
           str(FIRMWARE / 'balancebot_fw' / 'bbhold.c')]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)
    return exe


def test_c_codec_passes_shared_vectors(harness: Path) -> None:
    res = subprocess.run([str(harness), str(VECTORS_PATH)], capture_output=True, text=True,
                         timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    checks = int(re.search(r'(\d+) checks, 0 failures', res.stdout).group(1))
    assert checks > 100


def test_c_harness_detects_a_wrong_vector(harness: Path, tmp_path: Path) -> None:
    text = VECTORS_PATH.read_text().replace('crc 313233343536373839 29b1',
                                            'crc 313233343536373839 29b2')
    bad = tmp_path / 'bad.txt'
    bad.write_text(text)
    res = subprocess.run([str(harness), str(bad)], capture_output=True, text=True, timeout=60,
                         check=False)
    assert res.returncode == 1 and 'crc' in res.stderr


def test_c_harness_detects_a_wrong_hold_step(harness: Path, tmp_path: Path) -> None:
    lines = VECTORS_PATH.read_text().splitlines()
    # The first tick of the hold law in the 'handback' sequence: its mode 3 (HOLD) -> 2.
    i = next(i for i, ln in enumerate(lines) if ln.startswith('hold ') and ',3,1,0,0' in ln)
    lines[i] = lines[i].replace(',3,1,0,0', ',2,1,0,0')
    bad = tmp_path / 'bad.txt'
    bad.write_text('\n'.join(lines) + '\n')
    res = subprocess.run([str(harness), str(bad)], capture_output=True, text=True, timeout=60,
                         check=False)
    assert res.returncode == 1 and 'hold mode/counters' in res.stderr


RESULT = {'COBS': 1, 'LENGTH': 2, 'CRC': 3, 'VERSION': 4, 'TYPE': 5}


def _python_verdict(wire: bytes) -> str:
    try:
        raw = __import__('cobs').cobs.decode(wire)
    except Exception:
        return '1'
    try:
        frame = p.parse_raw(raw)
    except p.ProtocolError as exc:
        text = str(exc)
        for key, code in (('shorter', 2), ('crc', 3), ('version', 4), ('unknown frame', 5),
                          ('payload length', 2)):
            if key in text:
                return str(code)
        raise
    return ' '.join(['0', str(int(frame.payload.TYPE)), str(frame.seq),
                     *(str(int(v)) for v in frame.payload.fields())])


@pytest.mark.parametrize('seed', [0, 1])
def test_c_and_python_decoders_agree(harness: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    inputs: list[bytes] = []
    for i in range(3000):
        payload = [p.PwmFrame(int(rng.integers(-255, 256)), 3, i),
                   p.SensorFrame(i, (1, 2, 3), (4, 5, -6), (i, -i), 3, 1, 2, 0),
                   p.ConfigAckFrame(i, 0, p.ConfigFrame()), p.HelloFrame(1, 256)][i % 4]
        raw = bytearray(p.pack_raw(payload, i))
        if i % 3:  # corrupt two thirds of them in the raw content, then encode
            raw[int(rng.integers(0, len(raw)))] ^= int(rng.integers(1, 256))
            if rng.random() < 0.3:
                body = bytes(raw[:-2])
                raw = bytearray(body + p.CRC.pack(p.crc16_ccitt_false(body)))  # valid CRC
        wire = bytearray(__import__('cobs').cobs.encode(bytes(raw)))
        if i % 7 == 0:
            wire[int(rng.integers(0, len(wire)))] = int(rng.integers(1, 256))
        inputs.append(bytes(wire))
    res = subprocess.run([str(harness), '--stdin'], input='\n'.join(w.hex() for w in inputs),
                         capture_output=True, text=True, timeout=60, check=True)
    c_lines = res.stdout.splitlines()
    assert len(c_lines) == len(inputs)
    mismatches = [(w.hex(), c, _python_verdict(w)) for w, c in zip(inputs, c_lines, strict=True)
                  if c != _python_verdict(w)]
    assert mismatches == []
    assert sum(c.startswith('0 ') for c in c_lines) > 500


def test_firmware_builds_with_arduino_mk(tmp_path: Path) -> None:
    have = shutil.which('avr-gcc') is not None and Path('/usr/share/arduino/Arduino.mk').exists()
    require(have,
             'avr-gcc / arduino-mk not installed (apt-get install gcc-avr avr-libc '
             'arduino-core-avr arduino-mk)')
    env = dict(os.environ, BB_FIRMWARE_BUILD_DIR=str(tmp_path / 'fw'))
    res = subprocess.run(['bash', str(FIRMWARE / 'build.sh')], capture_output=True, text=True,
                         timeout=300, env=env, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
    m = re.search(r'flash (\d+) bytes .* RAM (\d+) bytes', res.stdout)
    assert m is not None, res.stdout
    flash, ram = int(m.group(1)), int(m.group(2))
    print(res.stdout)
    assert 4000 < flash < 253952 and 100 < ram < 8192 // 2
    assert list((tmp_path / 'fw').glob('*.hex'))
