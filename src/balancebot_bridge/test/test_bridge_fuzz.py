"""Decoder fault tests: >= 100 000 corrupted frames -> no crash, no corrupted frame accepted.

Every frame the decoder accepts must be bit-identical to a frame that was really sent (a
'false accept' is any other frame). Mutations: bit flips before COBS (CRC-16/CCITT-FALSE has
Hamming distance 4 at these lengths: 1-3 flips are always detected), bit flips, bursts, byte
substitutions, insertions, deletions and truncations on the wire bytes, merged frames and random
garbage. Beyond the CRC's guarantees a random corruption passes with probability <= 2^-16 per
frame that also survives the COBS structure and the length check per type.
"""

from __future__ import annotations

import numpy as np
import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from balancebot_bridge import protocol as p

N_BULK = 100_000


def _sample_payloads(rng: np.random.Generator) -> list[p.Payload]:
    out: list[p.Payload] = []
    for _ in range(64):
        i16 = rng.integers(-32768, 32768, size=8).tolist()
        out.append(p.SensorFrame(int(rng.integers(0, 2**32)), tuple(i16[:3]), tuple(i16[3:6]),
                                 (int(rng.integers(-2**31, 2**31)), int(rng.integers(-2**31,
                                                                                     2**31))),
                                 int(rng.integers(0, 256)), int(rng.integers(0, 256)),
                                 int(rng.integers(0, 65536)), int(rng.integers(0, 65536))))
        out.append(p.PwmFrame(int(rng.integers(-255, 256)), int(rng.integers(-255, 256)),
                              int(rng.integers(0, 65536))))
        out.append(p.HeartbeatEchoFrame(int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32))))
        out.append(p.ConfigAckFrame(int(rng.integers(0, 65536)), 0, p.ConfigFrame()))
    return out


def _flip_bits(data: bytes, n: int, rng: np.random.Generator) -> bytes:
    buf = bytearray(data)
    for bit in rng.choice(len(buf) * 8, size=n, replace=False):
        buf[bit // 8] ^= 1 << (bit % 8)
    return bytes(buf)


def corrupt(raw: bytes, wire: bytes, kind: int, rng: np.random.Generator) -> bytes:
    """One corrupted version of a frame (wire bytes, may contain 0x00 or lack the delimiter)."""
    body = wire[:-1]
    n = len(body)
    if kind == 0:    # 1-3 bit flips in the frame content (guaranteed detection)
        return cobs.encode(_flip_bits(raw, int(rng.integers(1, 4)), rng)) + b'\x00'
    if kind == 1:    # 1-4 bit flips on the wire
        return _flip_bits(body, int(rng.integers(1, 5)), rng) + b'\x00'
    if kind == 2:    # burst: up to 16 consecutive bits inverted/randomised on the wire
        start = int(rng.integers(0, n * 8 - 1))
        length = int(rng.integers(2, 17))
        buf = bytearray(body)
        for bit in range(start, min(start + length, n * 8)):
            if bit in (start, start + length - 1) or rng.random() < 0.5:
                buf[bit // 8] ^= 1 << (bit % 8)
        return bytes(buf) + b'\x00'
    if kind == 3:    # 1-4 random byte substitutions
        buf = bytearray(body)
        for i in rng.choice(n, size=int(rng.integers(1, 5)), replace=False):
            buf[i] = (buf[i] + int(rng.integers(1, 256))) % 256
        return bytes(buf) + b'\x00'
    if kind == 4:    # inserted bytes
        buf = bytearray(body)
        for _ in range(int(rng.integers(1, 4))):
            buf.insert(int(rng.integers(0, len(buf) + 1)), int(rng.integers(1, 256)))
        return bytes(buf) + b'\x00'
    if kind == 5:    # dropped bytes (a lossy UART)
        keep = np.ones(n, dtype=bool)
        keep[rng.choice(n, size=int(rng.integers(1, min(4, n))), replace=False)] = False
        return bytes(np.frombuffer(body, dtype=np.uint8)[keep]) + b'\x00'
    if kind == 6:    # truncated (delimiter kept)
        return body[:int(rng.integers(0, n))] + b'\x00'
    if kind == 7:    # garbage prefix glued to the frame (no delimiter between)
        junk = rng.integers(1, 256, size=int(rng.integers(1, 20)), dtype=np.uint8).tobytes()
        return junk + wire
    # kind 8: random garbage, any bytes
    return rng.integers(0, 256, size=int(rng.integers(1, 80)), dtype=np.uint8).tobytes() + b'\x00'


N_KINDS = 9


def run_bulk(seed: int, n_frames: int) -> dict[str, int]:
    """Corrupt ``n_frames`` frames with the seeded generator, decode them, count outcomes."""
    rng = np.random.default_rng(seed)
    payloads = _sample_payloads(rng)
    encoded = []
    for i, payload in enumerate(payloads):
        encoded.append((p.pack_raw(payload, i), p.encode(payload, i)))
    sent = {wire[:-1] for _, wire in encoded}  # every genuine frame (wire bytes)
    dec = p.StreamDecoder()
    false_accepts = 0
    genuine = 0
    kinds = rng.integers(0, N_KINDS, size=n_frames)
    picks = rng.integers(0, len(encoded), size=n_frames)
    for kind, pick in zip(kinds.tolist(), picks.tolist(), strict=True):
        raw, wire = encoded[pick]
        bad = corrupt(raw, wire, kind, rng)
        # A leading 0x00 resynchronises after garbage without a delimiter (as on the wire).
        for frame in dec.feed(b'\x00' + bad):
            if p.encode(frame.payload, frame.seq)[:-1] in sent:
                genuine += 1  # e.g. a truncation that kept the frame whole, or garbage prefix
            else:
                false_accepts += 1
    return {'frames': n_frames, 'false_accepts': false_accepts, 'genuine': genuine,
            'rejected': dec.stats.rejected, 'crc_errors': dec.stats.crc_errors}


@pytest.mark.parametrize('seed', [0, 1])
def test_bulk_corrupted_frames_never_accepted(seed: int) -> None:
    result = run_bulk(seed, N_BULK // 2)
    print(f'seed {seed}: {result}')
    assert result['false_accepts'] == 0
    # Only garbage-prefixed frames (kind 7) may legitimately survive; everything else is dropped.
    assert result['rejected'] >= 0.85 * result['frames']
    assert result['crc_errors'] > 0


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_crash_or_decode(data: bytes) -> None:
    dec = p.StreamDecoder()
    frames = dec.feed(data)
    frames += dec.feed(b'\x00')
    for frame in frames:  # only possible if the garbage holds a CRC-valid frame
        assert p.decode(p.encode(frame.payload, frame.seq)) == frame
    assert dec.stats.frames == len(frames)


@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 2**16 - 1), st.integers(-255, 255), st.integers(-255, 255),
       st.lists(st.integers(0, 14 * 8 - 1), min_size=1, max_size=3, unique=True))
def test_flipped_bits_always_detected(seq: int, left: int, right: int, bits: list[int]) -> None:
    raw = bytearray(p.pack_raw(p.PwmFrame(left, right, seq), seq))
    bits = [b for b in bits if b < len(raw) * 8] or [0]
    for bit in bits:
        raw[bit // 8] ^= 1 << (bit % 8)
    dec = p.StreamDecoder()
    assert dec.feed(cobs.encode(bytes(raw)) + b'\x00') == []
    assert dec.stats.rejected == 1


@settings(max_examples=2000, deadline=None)
@given(st.integers(0, N_KINDS - 1), st.integers(0, 2**32 - 1))
def test_hypothesis_corruptions_rejected(kind: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    payload = p.SensorFrame(int(rng.integers(0, 2**32)), (1, -2, 3), (4, -5, 6), (7, -8))
    raw, wire = p.pack_raw(payload, 9), p.encode(payload, 9)
    dec = p.StreamDecoder()
    frames = dec.feed(b'\x00' + corrupt(raw, wire, kind, rng))
    assert all(f == p.Frame(9, payload) for f in frames)
