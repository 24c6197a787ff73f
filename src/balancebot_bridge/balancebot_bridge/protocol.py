"""Binary serial protocol between the host and the Arduino Mega 2560 (see docs/serial-protocol.md).

Wire format of one frame::

    COBS( version:u8 | type:u8 | seq:u16 | payload | crc:u16 ) 0x00

All multi-byte fields are little-endian. The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF,
no reflection, no final XOR) over ``version .. payload`` and is sent little-endian. COBS removes
every 0x00 from the frame so 0x00 is the delimiter. Every sender numbers its frames with one u16
counter (wrapping); the receiver derives dropped and duplicated frames from gaps in it.

The same layout is implemented in C in ``firmware/balancebot_fw/bbproto.[ch]``; both codecs are
checked against the shared vectors in ``firmware/test/vectors.txt``.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar

from cobs import cobs

PROTOCOL_VERSION = 2  # 2: ARM, HOLD_CONFIG/HOLD_ACK, SENSOR mode and hold counters
HEADER = struct.Struct('<BBH')
CRC = struct.Struct('<H')
MAX_FRAME_BYTES = 64  # longest unencoded frame we accept (header + payload + CRC)
MAX_WIRE_BYTES = MAX_FRAME_BYTES + MAX_FRAME_BYTES // 254 + 2  # COBS overhead + delimiter
PWM_MAX = 255  # 8-bit analogWrite range of the Mega
STALE_WINDOW = 16  # a seq up to this far behind the last one is a duplicate/replay
RESYNC_GAP = 1000  # a jump further than this (either way) is a sender restart, not drops


class ProtocolError(ValueError):
    """A frame or field is invalid; the message names the offending field and value."""


class FrameType(IntEnum):
    """Frame type byte (robot->host types have the high nibble clear, host->robot 0x1x)."""

    SENSOR = 0x01
    HEARTBEAT_ECHO = 0x02
    CONFIG_ACK = 0x03
    FAULT = 0x04
    HELLO = 0x05
    HOLD_ACK = 0x06
    PWM = 0x11
    HEARTBEAT = 0x12
    CONFIG = 0x13
    ARM = 0x14
    HOLD_CONFIG = 0x15


class Status(IntEnum):
    """Bits of the sensor frame's ``status`` byte."""

    MOTORS_ENABLED = 0x01
    IMU_OK = 0x02
    CONFIGURED = 0x04
    HOST_ALIVE = 0x08
    ARMED = 0x10         # armed: PWM frames are applied (the board starts disarmed)
    HOLD = 0x20          # on-board hold mode (or its hand-back blend) drives the motors


class Mode(IntEnum):
    """Motor mode of the board (SENSOR ``mode``; ``hold.py`` / ``bbhold.c``)."""

    DISARMED = 0   # motors off, PWM frames ignored (boot, CONFIG, ARM 0 / e-stop)
    IDLE = 1       # armed, motors off: no PWM since arming, or the hold timeout passed
    HOST = 2       # the host's PWM drives the motors
    HOLD = 3       # no fresh PWM for hold_after_ms: the on-board law balances
    HANDBACK = 4   # fresh PWM again: blending from the hold output to the host's PWM
    TILT = 5       # |tilt| beyond the fall limit (or no IMU): motors off


class Fault(IntEnum):
    """Bits of the ``faults`` byte (sensor and fault frames)."""

    WATCHDOG = 0x01      # no valid PWM command within the watchdog time: motors off
    TILT = 0x02          # |tilt| beyond the fall limit: motors off until back within half of it
    IMU = 0x04           # I2C read of the MPU6050 failed
    OVERRUN = 0x08       # the 100 Hz sample tick came before the previous one was processed
    RX_ERROR = 0x10      # the board dropped a corrupted frame since the last report
    CONFIG_REJECTED = 0x20


class AckResult(IntEnum):
    """Result code of a CONFIG_ACK."""

    OK = 0
    BAD_RATE = 1
    BAD_ACCEL_RANGE = 2
    BAD_GYRO_RANGE = 3
    BAD_WATCHDOG = 4
    BAD_FALL_LIMIT = 5
    BAD_DLPF = 6
    BAD_HOLD_TIMING = 7
    BAD_HOLD_GAIN = 8
    NOT_CONFIGURED = 9


ACCEL_RANGES_G = (2, 4, 8, 16)
GYRO_RANGES_DPS = (250, 500, 1000, 2000)


@dataclass(frozen=True)
class SensorFrame:
    """Robot->host every Ts: raw MPU6050 counts (chip axes), encoder counts, flags."""

    t_us: int
    accel: tuple[int, int, int]
    gyro: tuple[int, int, int]
    encoders: tuple[int, int]
    status: int = 0
    faults: int = 0
    last_cmd_seq: int = 0
    rx_errors: int = 0
    mode: int = 0             # Mode
    hold_entries: int = 0     # wrapping count of hold-mode engagements since boot
    hold_handbacks: int = 0   # wrapping count of hand-backs to the host since boot

    TYPE: ClassVar[FrameType] = FrameType.SENSOR
    FMT: ClassVar[struct.Struct] = struct.Struct('<I3h3h2iBBHHBHH')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.t_us, *self.accel, *self.gyro, *self.encoders, self.status, self.faults,
                self.last_cmd_seq, self.rx_errors, self.mode, self.hold_entries,
                self.hold_handbacks)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> SensorFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8]), v[9], v[10],
                   v[11], v[12], v[13], v[14], v[15])


@dataclass(frozen=True)
class PwmFrame:
    """Host->robot: signed PWM per motor in [-255, 255]; ``sensor_seq`` = sample it answers."""

    left: int
    right: int
    sensor_seq: int = 0

    TYPE: ClassVar[FrameType] = FrameType.PWM
    FMT: ClassVar[struct.Struct] = struct.Struct('<hhH')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.left, self.right, self.sensor_seq)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> PwmFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


@dataclass(frozen=True)
class HeartbeatFrame:
    """Host->robot ping; ``token`` is echoed back unchanged (host time, us, for round trips)."""

    token: int

    TYPE: ClassVar[FrameType] = FrameType.HEARTBEAT
    FMT: ClassVar[struct.Struct] = struct.Struct('<I')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.token,)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> HeartbeatFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


@dataclass(frozen=True)
class HeartbeatEchoFrame:
    """Robot->host answer to a heartbeat: the host's token and the board time (us)."""

    token: int
    t_us: int

    TYPE: ClassVar[FrameType] = FrameType.HEARTBEAT_ECHO
    FMT: ClassVar[struct.Struct] = struct.Struct('<II')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.token, self.t_us)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> HeartbeatEchoFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


@dataclass(frozen=True)
class ConfigFrame:
    """Host->robot configuration, answered by a :class:`ConfigAckFrame`.

    rate_hz: sensor frame rate; accel_range_g in (2, 4, 8, 16); gyro_range_dps in (250, 500,
    1000, 2000); watchdog_ms: motors off after this long without a valid PWM frame (10..1000);
    fall_limit_cdeg: on-board tilt limit in 0.01 deg (500..9000); dlpf: MPU6050 DLPF_CFG 0..6.
    """

    rate_hz: int = 100
    accel_range_g: int = 2
    gyro_range_dps: int = 250
    watchdog_ms: int = 100
    fall_limit_cdeg: int = 4500
    dlpf: int = 3

    TYPE: ClassVar[FrameType] = FrameType.CONFIG
    FMT: ClassVar[struct.Struct] = struct.Struct('<HBHHHB')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.rate_hz, self.accel_range_g, self.gyro_range_dps, self.watchdog_ms,
                self.fall_limit_cdeg, self.dlpf)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> ConfigFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)

    def check(self) -> AckResult:
        """Validate the values the way the firmware does (``bb_config_check`` in bbproto.c)."""
        if self.rate_hz not in (50, 100, 200):
            return AckResult.BAD_RATE
        if self.accel_range_g not in ACCEL_RANGES_G:
            return AckResult.BAD_ACCEL_RANGE
        if self.gyro_range_dps not in GYRO_RANGES_DPS:
            return AckResult.BAD_GYRO_RANGE
        if not 10 <= self.watchdog_ms <= 1000:
            return AckResult.BAD_WATCHDOG
        if not 500 <= self.fall_limit_cdeg <= 9000:
            return AckResult.BAD_FALL_LIMIT
        if not 0 <= self.dlpf <= 6:
            return AckResult.BAD_DLPF
        return AckResult.OK


@dataclass(frozen=True)
class ConfigAckFrame:
    """Robot->host: ``config_seq`` = seq of the CONFIG frame answered, ``result`` an AckResult."""

    config_seq: int
    result: int
    config: ConfigFrame = field(default_factory=ConfigFrame)

    TYPE: ClassVar[FrameType] = FrameType.CONFIG_ACK
    FMT: ClassVar[struct.Struct] = struct.Struct('<HB' + ConfigFrame.FMT.format[1:])

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.config_seq, self.result, *self.config.fields())

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> ConfigAckFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(v[0], v[1], ConfigFrame.from_fields(tuple(v[2:])))


@dataclass(frozen=True)
class FaultFrame:
    """Robot->host on every change of the fault byte: new faults, the ones just raised, time."""

    faults: int
    raised: int
    t_us: int

    TYPE: ClassVar[FrameType] = FrameType.FAULT
    FMT: ClassVar[struct.Struct] = struct.Struct('<BBI')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.faults, self.raised, self.t_us)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> FaultFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


@dataclass(frozen=True)
class HelloFrame:
    """Robot->host after every (re)boot: AVR MCUSR reset cause bits and firmware version."""

    reset_cause: int
    firmware_version: int

    TYPE: ClassVar[FrameType] = FrameType.HELLO
    FMT: ClassVar[struct.Struct] = struct.Struct('<BH')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.reset_cause, self.firmware_version)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> HelloFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


@dataclass(frozen=True)
class ArmFrame:
    """Host->robot: ``arm`` 1 arms, 0 disarms at once (the e-stop).

    Armed, PWM frames are applied from the next one on; disarmed, the motors are off and PWM
    frames are ignored. Confirmed by the ARMED status bit of the SENSOR frames.
    """

    arm: int

    TYPE: ClassVar[FrameType] = FrameType.ARM
    FMT: ClassVar[struct.Struct] = struct.Struct('<B')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.arm,)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> ArmFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)


HOLD_GAIN_SCALE = 1e-6   # HOLD_CONFIG gains are integers in micro-duty per unit
HOLD_GAIN_MAX = 100_000_000   # |gain| <= 100 duty per unit
HOLD_TIMEOUT_MAX_MS = 5000
HOLD_HANDBACK_MAX = 50


@dataclass(frozen=True)
class HoldConfigFrame:
    """Host->robot: the on-board hold law and its timing (answered by a :class:`HoldAckFrame`).

    duty = 1e-6 (k_tilt theta + k_rate theta_dot + k_wheel wheel_rate), theta in rad from the
    board's complementary filter, theta_dot in rad/s (gyro), wheel_rate in encoder counts/s
    (mean of both wheels); PWM = sign(duty) (dead_zone + |duty| (255 - dead_zone)), saturated.
    after_ms: hold engages once the newest valid PWM is older (0: hold off, the watchdog_ms of
    CONFIG stops the motors); timeout_ms: motors off once it is older (after_ms < timeout_ms
    <= 5000); handback_ticks: sample periods over which the output blends from the hold output
    to the host's PWM when fresh commands resume (0..50).
    """

    k_tilt: int = 0
    k_rate: int = 0
    k_wheel: int = 0
    after_ms: int = 0
    timeout_ms: int = 1500
    handback_ticks: int = 5
    dead_zone: int = 0

    TYPE: ClassVar[FrameType] = FrameType.HOLD_CONFIG
    FMT: ClassVar[struct.Struct] = struct.Struct('<iiiHHBB')

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.k_tilt, self.k_rate, self.k_wheel, self.after_ms, self.timeout_ms,
                self.handback_ticks, self.dead_zone)

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> HoldConfigFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(*v)

    def check(self) -> AckResult:
        """Validate the way the firmware does (``bb_hold_check`` in bbproto.c)."""
        if self.after_ms != 0 and not (10 <= self.after_ms < self.timeout_ms
                                       <= HOLD_TIMEOUT_MAX_MS):
            return AckResult.BAD_HOLD_TIMING
        if self.handback_ticks > HOLD_HANDBACK_MAX or self.dead_zone > 200:
            return AckResult.BAD_HOLD_TIMING
        if any(abs(k) > HOLD_GAIN_MAX for k in (self.k_tilt, self.k_rate, self.k_wheel)):
            return AckResult.BAD_HOLD_GAIN
        return AckResult.OK

    @property
    def enabled(self) -> bool:
        """Hold mode is on (after_ms > 0)."""
        return self.after_ms > 0


@dataclass(frozen=True)
class HoldAckFrame:
    """Robot->host: ``config_seq`` = seq of the HOLD_CONFIG answered, result, the one in force."""

    config_seq: int
    result: int
    config: HoldConfigFrame = field(default_factory=HoldConfigFrame)

    TYPE: ClassVar[FrameType] = FrameType.HOLD_ACK
    FMT: ClassVar[struct.Struct] = struct.Struct('<HB' + HoldConfigFrame.FMT.format[1:])

    def fields(self) -> tuple[int, ...]:
        """Flat field tuple in wire order."""
        return (self.config_seq, self.result, *self.config.fields())

    @classmethod
    def from_fields(cls, v: tuple[int, ...]) -> HoldAckFrame:
        """Build from the flat tuple of :meth:`fields`."""
        return cls(v[0], v[1], HoldConfigFrame.from_fields(tuple(v[2:])))


Payload = (SensorFrame | PwmFrame | HeartbeatFrame | HeartbeatEchoFrame | ConfigFrame
           | ConfigAckFrame | FaultFrame | HelloFrame | ArmFrame | HoldConfigFrame
           | HoldAckFrame)
PAYLOAD_CLASSES: dict[int, type] = {
    cls.TYPE: cls for cls in (SensorFrame, PwmFrame, HeartbeatFrame, HeartbeatEchoFrame,
                              ConfigFrame, ConfigAckFrame, FaultFrame, HelloFrame, ArmFrame,
                              HoldConfigFrame, HoldAckFrame)
}


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its sequence number and typed payload."""

    seq: int
    payload: Payload


def crc16_ccitt_false(data: bytes, value: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (check value of b'123456789' is 0x29B1), via ``binascii.crc_hqx``."""
    return binascii.crc_hqx(data, value)


def pack_raw(payload: Payload, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Header + payload + CRC, before COBS (raises ProtocolError on out-of-range fields)."""
    if not 0 <= seq <= 0xFFFF:
        msg = f'seq must be in 0..65535, got {seq!r}'
        raise ProtocolError(msg)
    try:
        body = HEADER.pack(version, payload.TYPE, seq) + payload.FMT.pack(*payload.fields())
    except struct.error as exc:
        msg = f'{type(payload).__name__} field out of range: {payload!r} ({exc})'
        raise ProtocolError(msg) from None
    return body + CRC.pack(crc16_ccitt_false(body))


def encode(payload: Payload, seq: int) -> bytes:
    """Complete wire bytes of one frame: COBS(raw) + 0x00."""
    return cobs.encode(pack_raw(payload, seq)) + b'\x00'


def parse_raw(raw: bytes) -> Frame:
    """Check and unpack one COBS-decoded frame; raises ProtocolError naming what is wrong."""
    if len(raw) < HEADER.size + CRC.size:
        msg = f'frame length {len(raw)} shorter than header + CRC ({HEADER.size + CRC.size})'
        raise ProtocolError(msg)
    body, (crc_rx,) = raw[:-CRC.size], CRC.unpack(raw[-CRC.size:])
    crc_calc = crc16_ccitt_false(body)
    if crc_rx != crc_calc:
        msg = f'crc mismatch: received 0x{crc_rx:04x}, computed 0x{crc_calc:04x}'
        raise ProtocolError(msg)
    version, ftype, seq = HEADER.unpack_from(body)
    if version != PROTOCOL_VERSION:
        msg = f'protocol version {version} != {PROTOCOL_VERSION}'
        raise ProtocolError(msg)
    cls = PAYLOAD_CLASSES.get(ftype)
    if cls is None:
        msg = f'unknown frame type 0x{ftype:02x}'
        raise ProtocolError(msg)
    data = body[HEADER.size:]
    if len(data) != cls.FMT.size:
        msg = f'{cls.__name__} payload length {len(data)} != {cls.FMT.size}'
        raise ProtocolError(msg)
    return Frame(seq, cls.from_fields(cls.FMT.unpack(data)))


def decode(wire: bytes) -> Frame:
    """Decode one frame from its wire bytes (with or without the trailing 0x00)."""
    if wire.endswith(b'\x00'):
        wire = wire[:-1]
    if b'\x00' in wire:
        msg = 'delimiter 0x00 inside a frame'
        raise ProtocolError(msg)
    try:
        raw = cobs.decode(wire)
    except cobs.DecodeError as exc:
        msg = f'cobs decode failed: {exc}'
        raise ProtocolError(msg) from None
    return parse_raw(raw)


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder` (all monotonically increasing)."""

    frames: int = 0
    bytes: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    length_errors: int = 0
    version_errors: int = 0
    type_errors: int = 0
    overflows: int = 0

    @property
    def rejected(self) -> int:
        """All frames dropped for any reason."""
        return (self.crc_errors + self.cobs_errors + self.length_errors + self.version_errors
                + self.type_errors + self.overflows)


class StreamDecoder:
    """Split a byte stream at 0x00 and decode frames; bad frames are counted and dropped.

    ``feed`` never raises on corrupted input: every failure ends in one of the counters of
    :attr:`stats`. A run of more than ``MAX_WIRE_BYTES`` without delimiter is discarded up to the
    next 0x00 (one overflow counted).
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._overflow = False

    def reset(self) -> None:
        """Drop any partial frame (e.g. after reopening the port)."""
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes) -> list[Frame]:
        """Consume bytes; return the frames completed by them (in order)."""
        out: list[Frame] = []
        self.stats.bytes += len(data)
        start = 0
        while True:
            end = data.find(b'\x00', start)
            if end < 0:
                self._append(data[start:])
                return out
            self._append(data[start:end])
            chunk, overflow = bytes(self._buf), self._overflow
            self.reset()
            start = end + 1
            if overflow:
                continue
            if not chunk:
                continue  # empty frame (back-to-back delimiters): resync filler, not an error
            frame = self._decode_one(chunk)
            if frame is not None:
                out.append(frame)

    def _append(self, data: bytes) -> None:
        if self._overflow:
            return
        self._buf += data
        if len(self._buf) > MAX_WIRE_BYTES:
            self.stats.overflows += 1
            self._overflow = True
            self._buf.clear()

    def _decode_one(self, chunk: bytes) -> Frame | None:
        try:
            raw = cobs.decode(chunk)
        except cobs.DecodeError:
            self.stats.cobs_errors += 1
            return None
        if len(raw) < HEADER.size + CRC.size:
            self.stats.length_errors += 1
            return None
        body, (crc_rx,) = raw[:-CRC.size], CRC.unpack(raw[-CRC.size:])
        if crc16_ccitt_false(body) != crc_rx:
            self.stats.crc_errors += 1
            return None
        version, ftype, seq = HEADER.unpack_from(body)
        if version != PROTOCOL_VERSION:
            self.stats.version_errors += 1
            return None
        cls = PAYLOAD_CLASSES.get(ftype)
        if cls is None:
            self.stats.type_errors += 1
            return None
        data = body[HEADER.size:]
        if len(data) != cls.FMT.size:
            self.stats.length_errors += 1
            return None
        self.stats.frames += 1
        return Frame(seq, cls.from_fields(cls.FMT.unpack(data)))


class SeqTracker:
    """Count dropped and duplicated frames from a sender's wrapping u16 sequence numbers."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.dropped = 0
        self.duplicated = 0
        self.resyncs = 0

    def reset(self) -> None:
        """Forget the last seq (after a board reset or reconnect); counters are kept."""
        self.last = None

    def update(self, seq: int) -> bool:
        """Register ``seq``; False when it is a duplicate (the caller should ignore the frame)."""
        if self.last is None:
            self.last = seq
            return True
        gap = (seq - self.last) & 0xFFFF
        if gap == 0 or gap >= 0x10000 - STALE_WINDOW:
            self.duplicated += 1  # the same or a recent frame again: ignore it
            return False
        if gap > RESYNC_GAP:  # far ahead or far behind: the sender restarted
            self.resyncs += 1
        else:
            self.dropped += gap - 1
        self.last = seq
        return True


def wire_size(payload_cls: type) -> int:
    """Bytes on the wire for one frame of this type (COBS adds 1 byte per 254, plus 0x00)."""
    raw = HEADER.size + payload_cls.FMT.size + CRC.size
    return raw + 1 + raw // 254 + 1


def link_load(baud: int = 115200, rate_hz: float = 100.0,
              heartbeat_hz: float = 10.0) -> dict[str, float]:
    """Fraction of the UART capacity used per direction (8N1: 10 bit times per byte).

    Robot->host: a SENSOR frame per sample + a HEARTBEAT_ECHO per heartbeat; host->robot: a PWM
    frame per sample + a HEARTBEAT. Returns bytes/s and the load fraction of each direction.
    """
    if baud <= 0 or rate_hz <= 0:
        msg = f'baud and rate_hz must be > 0, got baud={baud!r} rate_hz={rate_hz!r}'
        raise ProtocolError(msg)
    capacity = baud / 10.0
    up = wire_size(SensorFrame) * rate_hz + wire_size(HeartbeatEchoFrame) * heartbeat_hz
    down = wire_size(PwmFrame) * rate_hz + wire_size(HeartbeatFrame) * heartbeat_hz
    return {'capacity_bytes_per_s': capacity,
            'robot_to_host_bytes_per_s': up, 'robot_to_host_load': up / capacity,
            'host_to_robot_bytes_per_s': down, 'host_to_robot_load': down / capacity,
            'sensor_frame_wire_bytes': float(wire_size(SensorFrame)),
            'pwm_frame_wire_bytes': float(wire_size(PwmFrame))}
