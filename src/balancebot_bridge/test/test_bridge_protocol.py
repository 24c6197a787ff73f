"""Protocol codec: CRC and COBS cross-checks, shared vectors, round trips, errors, link load."""

from __future__ import annotations

import binascii
import subprocess
import sys

import crc as crc_pkg
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from balancebot_bridge import protocol as p
from balancebot_bridge import vectors

CALC = crc_pkg.Calculator(crc_pkg.Crc16.IBM_3740)  # = CRC-16/CCITT-FALSE


def reference_cobs_encode(data: bytes) -> bytes:
    """Textbook COBS (Cheshire & Baker) written independently of both codecs."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b'\xff' + block
                block.clear()
    # A block of exactly 254 bytes at the very end needs no extra code byte.
    if block or not data or data[-1] == 0 or len(out) == 0 or out[-255] != 0xFF:
        out += bytes([len(block) + 1]) + block
    return bytes(out)


def test_crc_check_value() -> None:
    assert p.crc16_ccitt_false(b'123456789') == 0x29B1


@given(st.binary(max_size=300))
def test_crc_matches_independent_implementations(data: bytes) -> None:
    assert p.crc16_ccitt_false(data) == CALC.checksum(data) == binascii.crc_hqx(data, 0xFFFF)


@given(st.binary(max_size=600))
def test_cobs_matches_reference(data: bytes) -> None:
    from cobs import cobs

    # The reference encoder is ambiguous for inputs ending in a full 254-byte zero-free block.
    assume(not (data and len(data) % 254 == 0 and 0 not in data[-254:]))
    assert cobs.encode(data) == reference_cobs_encode(data)


def test_core_imports_without_rclpy() -> None:
    code = ("import sys; sys.modules['rclpy'] = None; "
            'import balancebot_bridge.protocol, balancebot_bridge.motor_map, '
            'balancebot_bridge.vectors, balancebot_bridge.link, balancebot_bridge.sim_board')
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)


def test_shared_vectors_file_is_frozen() -> None:
    # The C harness reads the same file (test_bridge_firmware.py); any codec change shows here.
    assert vectors.VECTORS_PATH.read_text() == vectors.generate()


def test_vectors_decode_to_their_fields() -> None:
    seen = set()
    for line in vectors.VECTORS_PATH.read_text().splitlines():
        kind, *rest = line.split(' ')
        if kind == 'frame':
            name, seq, fields, raw, wire = rest
            frame = p.decode(bytes.fromhex(wire))
            assert frame.seq == int(seq)
            assert frame.payload.TYPE.name == name
            assert list(frame.payload.fields()) == [int(v) for v in fields.split(',')]
            assert p.parse_raw(bytes.fromhex(raw)) == frame
            seen.add(name)
        elif kind == 'bad':
            with pytest.raises(p.ProtocolError):
                p.decode(bytes.fromhex(rest[1]))
    assert seen == {t.name for t in p.FrameType}


int16 = st.integers(-32768, 32767)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u8 = st.integers(0, 255)
payloads = st.one_of(
    st.builds(p.SensorFrame, u32, st.tuples(int16, int16, int16), st.tuples(int16, int16, int16),
              st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1)),
              u8, u8, u16, u16),
    st.builds(p.PwmFrame, int16, int16, u16),
    st.builds(p.HeartbeatFrame, u32),
    st.builds(p.HeartbeatEchoFrame, u32, u32),
    st.builds(p.ConfigFrame, u16, u8, u16, u16, u16, u8),
    st.builds(p.ConfigAckFrame, u16, u8, st.builds(p.ConfigFrame, u16, u8, u16, u16, u16, u8)),
    st.builds(p.FaultFrame, u8, u8, u32),
    st.builds(p.HelloFrame, u8, u16),
)


@given(payloads, u16)
def test_round_trip(payload: p.Payload, seq: int) -> None:
    wire = p.encode(payload, seq)
    assert wire.endswith(b'\x00') and wire.count(0) == 1
    assert len(wire) == p.wire_size(type(payload))
    assert p.decode(wire) == p.Frame(seq, payload)


@settings(max_examples=60)
@given(st.lists(st.tuples(payloads, u16), min_size=1, max_size=8), st.data())
def test_stream_decoder_any_chunking(frames: list, data: st.DataObject) -> None:
    stream = b''.join(p.encode(pl, seq) for pl, seq in frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    dec = p.StreamDecoder()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += dec.feed(stream[a:b])
    assert out == [p.Frame(seq, pl) for pl, seq in frames]
    assert dec.stats.rejected == 0


@pytest.mark.parametrize(('wire', 'match'), [
    (b'\x05\x01\x02', 'cobs decode failed'),
    (b'\x03\x01\x11', 'shorter than header'),
    (p.encode(p.PwmFrame(1, 2, 3), 4)[:-2] + b'\x01', 'crc mismatch'),
    (b'\x01\x00\x02', 'delimiter 0x00 inside'),
])
def test_decode_errors_name_the_problem(wire: bytes, match: str) -> None:
    with pytest.raises(p.ProtocolError, match=match):
        p.decode(wire)


def _sealed(body: bytes) -> bytes:
    from cobs import cobs

    return cobs.encode(body + p.CRC.pack(p.crc16_ccitt_false(body)))


@pytest.mark.parametrize(('body', 'match'), [
    (b'\x01\x11\x00\x00' + bytes(6), 'protocol version 1 != 2'),
    (b'\x02\x7e\x00\x00' + bytes(6), 'unknown frame type 0x7e'),
    (b'\x02\x11\x00\x00' + bytes(5), 'PwmFrame payload length 5 != 6'),
])
def test_parse_errors_name_the_field(body: bytes, match: str) -> None:
    with pytest.raises(p.ProtocolError, match=match):
        p.decode(_sealed(body))


def test_pack_rejects_out_of_range_fields() -> None:
    with pytest.raises(p.ProtocolError, match='PwmFrame field out of range'):
        p.encode(p.PwmFrame(40000, 0, 0), 1)
    with pytest.raises(p.ProtocolError, match=r'seq must be in 0\.\.65535, got 70000'):
        p.encode(p.PwmFrame(0, 0, 0), 70000)


def test_stream_decoder_counts_each_error_kind() -> None:
    dec = p.StreamDecoder()
    good = p.encode(p.HeartbeatFrame(7), 1)
    flipped = bytearray(good)
    flipped[3] ^= 0x04
    dec.feed(bytes(flipped) + b'\x05\x01\x02\x00' + b'\x02\x01\x00' + _sealed(
        b'\x01\x12\x00\x00' + bytes(4)) + b'\x00' + _sealed(b'\x02\x7e\x00\x00') + b'\x00')
    dec.feed(b'\x55' * (3 * p.MAX_WIRE_BYTES) + b'\x00\x00\x00')
    assert dec.feed(good) == [p.Frame(1, p.HeartbeatFrame(7))]
    s = dec.stats
    assert (s.crc_errors, s.cobs_errors, s.length_errors, s.version_errors, s.type_errors,
            s.overflows, s.frames) == (1, 1, 1, 1, 1, 1, 1)


def test_seq_tracker_counts_drops_duplicates_and_wrap() -> None:
    t = p.SeqTracker()
    for seq in (65533, 65534, 65535, 0, 2, 2, 1, 5):
        t.update(seq)
    assert (t.dropped, t.duplicated) == (1 + 2, 2)
    t.update(40000)  # far ahead: the sender restarted
    t.update(0)  # far behind: restarted again (not a replay of an old frame)
    assert t.resyncs == 2 and t.dropped == 3 and t.last == 0


def test_config_check_matches_firmware_rules() -> None:
    assert p.ConfigFrame().check() == p.AckResult.OK
    assert p.ConfigFrame(gyro_range_dps=300).check() == p.AckResult.BAD_GYRO_RANGE
    assert p.ConfigFrame(watchdog_ms=5).check() == p.AckResult.BAD_WATCHDOG


def test_link_load_under_half_of_115200_at_100_hz() -> None:
    load = p.link_load(115200, 100.0, heartbeat_hz=10.0)
    assert load['sensor_frame_wire_bytes'] == 43 and load['pwm_frame_wire_bytes'] == 14
    assert load['robot_to_host_bytes_per_s'] == 43 * 100 + 16 * 10
    assert load['host_to_robot_bytes_per_s'] == 14 * 100 + 12 * 10
    assert load['robot_to_host_load'] < 0.5 and load['host_to_robot_load'] < 0.5
    with pytest.raises(p.ProtocolError, match='baud=0'):
        p.link_load(0)


def test_hold_config_check_matches_firmware_rules() -> None:
    ok = p.HoldConfigFrame(1, 2, 3, 25, 1500, 5, 20)
    assert ok.check() == p.AckResult.OK and ok.enabled
    assert p.HoldConfigFrame(after_ms=0, timeout_ms=0).check() == p.AckResult.OK  # hold off
    assert p.HoldConfigFrame(after_ms=1500, timeout_ms=1500).check() == p.AckResult.BAD_HOLD_TIMING
    assert p.HoldConfigFrame(k_rate=-p.HOLD_GAIN_MAX - 1).check() == p.AckResult.BAD_HOLD_GAIN


def test_v2_frames_round_trip() -> None:
    for payload in (p.ArmFrame(1), p.HoldConfigFrame(-5, 6, -7, 30, 900, 3, 20),
                    p.HoldAckFrame(9, 0, p.HoldConfigFrame(1, 2, 3, 25, 1500, 5, 20)),
                    p.SensorFrame(1, (1, 2, 3), (4, 5, 6), (7, 8), 0x30, 0, 1, 2,
                                  p.Mode.HANDBACK, 65535, 7)):
        assert p.decode(p.encode(payload, 3)) == p.Frame(3, payload)
