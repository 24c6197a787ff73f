"""Serial link to the board (pyserial, no ROS): open with board-reset wait, read thread, reconnect.

:class:`SerialLink` owns the port. Its thread opens the port (pyserial asserts DTR on open, which
resets an Arduino Mega through its auto-reset capacitor; we pulse DTR once more so a board that was
already running restarts from a known state), waits for the bootloader to hand over to the sketch
(until a HELLO frame arrives or ``reset_wait_s`` passes), then reads and decodes frames and hands
them to ``on_frame(frame, t_rx_monotonic_s)``; with ``heartbeat_period_s`` > 0 the thread also
sends a HEARTBEAT (token = CLOCK_MONOTONIC us) at that period while connected, so the board hears a
live host whenever the link itself runs. Any read/write error (unplug), or no byte for
``link_timeout_s`` (a cut wire), closes the port; it is reopened every ``reconnect_period_s``.
Statistics live in :class:`LinkStats`; the decoder counters in :attr:`SerialLink.decoder`. An
exception raised by ``on_frame`` is counted (``frame_handler_errors``), logged at most once a
second and the frame skipped: the thread keeps reading (:class:`FrameHandlerGuard`).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from balancebot_bridge import protocol as p


class LinkError(RuntimeError):
    """The link was configured with invalid values."""


@dataclass
class LinkStats:
    """Connection-level counters (monotonic)."""

    connects: int = 0
    disconnects: int = 0
    open_failures: int = 0
    stale_timeouts: int = 0
    frames_tx: int = 0
    bytes_tx: int = 0
    tx_dropped: int = 0  # frames not sent because the port was closed or the write failed
    heartbeats_tx: int = 0


class FrameHandlerGuard:
    """Call ``on_frame`` for a reader thread that must survive a bug in it.

    An exception is counted in :attr:`errors` and logged (at most once per ``log_period_s``);
    the frame is skipped and the reader keeps reading.
    """

    def __init__(self, log: Callable[[str], None], log_period_s: float = 1.0) -> None:
        self.errors = 0
        self._log = log
        self._log_period_s = log_period_s
        self._next_log = -math.inf

    def __call__(self, on_frame: Callable[[p.Frame, float], None], frame: p.Frame,
                 t_rx: float) -> None:
        """``on_frame(frame, t_rx)``; never raises an ``Exception``."""
        try:
            on_frame(frame, t_rx)
        except Exception as exc:   # any bug in the handler: the link must keep reading
            self.errors += 1
            now = time.monotonic()
            if now >= self._next_log:
                self._next_log = now + self._log_period_s
                self._log(f'frame handler failed on {type(frame.payload).__name__} '
                          f'({self.errors} so far), frame skipped: {type(exc).__name__}: {exc}')


def check_link_settings(baud: int, reset_wait_s: float, reconnect_period_s: float,
                        link_timeout_s: float) -> None:
    """Raise :class:`LinkError` for a non-positive baud rate or a negative time (s)."""
    if baud <= 0:
        msg = f'baud must be > 0, got {baud!r}'
        raise LinkError(msg)
    for name, value in (('reset_wait_s', reset_wait_s),
                        ('reconnect_period_s', reconnect_period_s),
                        ('link_timeout_s', link_timeout_s)):
        if not value >= 0.0:
            msg = f'{name} must be >= 0, got {value!r}'
            raise LinkError(msg)


class SerialLink:
    """Threaded serial port with reconnect (see module docstring)."""

    def __init__(self, port: str, baud: int, on_frame: Callable[[p.Frame, float], None], *,
                 on_connect: Callable[[], None] | None = None,
                 on_disconnect: Callable[[str], None] | None = None,
                 reset_wait_s: float = 2.0, reconnect_period_s: float = 1.0,
                 link_timeout_s: float = 0.5, pulse_dtr: bool = True,
                 log: Callable[[str], None] | None = None,
                 serial_factory: Callable[..., serial.Serial] = serial.Serial,
                 heartbeat_period_s: float = 0.0) -> None:
        check_link_settings(baud, reset_wait_s, reconnect_period_s, link_timeout_s)
        self.port = port
        self.baud = baud
        self.on_frame = on_frame
        self.on_connect = on_connect
        self.on_disconnect = on_disconnect
        self.reset_wait_s = reset_wait_s
        self.reconnect_period_s = reconnect_period_s
        self.link_timeout_s = link_timeout_s
        self.pulse_dtr = pulse_dtr
        self.heartbeat_period_s = heartbeat_period_s
        self.log = log or (lambda _msg: None)
        self.serial_factory = serial_factory
        self.decoder = p.StreamDecoder()
        self.stats = LinkStats()
        self.connected = threading.Event()
        self._ser: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._seq = 0
        self._stop = threading.Event()
        self._hello = threading.Event()
        self._thread: threading.Thread | None = None
        self._guard = FrameHandlerGuard(self.log)

    @property
    def frame_handler_errors(self) -> int:
        """Exceptions raised by ``on_frame`` so far (each frame skipped, reading went on)."""
        return self._guard.errors

    # ------------------------------------------------------------------------------ api
    def start(self) -> None:
        """Start the connect/read thread."""
        self._thread = threading.Thread(target=self._run, name='serial_link', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the port (call :meth:`send` with a stop frame first)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._close('stopped')

    def send(self, payload: p.Payload) -> int | None:
        """Encode and write one frame; returns its seq, None when it could not be written."""
        with self._write_lock:
            ser = self._ser
            if ser is None or not self.connected.is_set():
                self.stats.tx_dropped += 1
                return None
            seq = self._seq
            wire = p.encode(payload, seq)
            try:
                ser.write(wire)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                self.stats.tx_dropped += 1
                self.log(f'write failed on {self.port}: {exc}')
                return None
            self._seq = (seq + 1) & 0xFFFF
            self.stats.frames_tx += 1
            self.stats.bytes_tx += len(wire)
            return seq

    def flush(self) -> None:
        """Wait until the written bytes left the host (best effort)."""
        ser = self._ser
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError, termios_error()):
                ser.flush()

    # --------------------------------------------------------------------------- thread
    def _open(self) -> bool:
        try:
            ser = self.serial_factory(self.port, self.baud, timeout=0.02, write_timeout=0.2)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.stats.open_failures += 1
            if self.stats.open_failures in (1, 10) or self.stats.open_failures % 60 == 0:
                self.log(f'cannot open {self.port}: {exc} (retrying every '
                         f'{self.reconnect_period_s} s)')
            return False
        if self.pulse_dtr:
            # DTR low -> high resets the Mega (auto-reset capacitor); ptys ignore it.
            with contextlib.suppress(serial.SerialException, OSError, termios_error()):
                ser.dtr = False
                time.sleep(0.05)
                ser.dtr = True
        with contextlib.suppress(serial.SerialException, OSError, termios_error()):
            ser.reset_input_buffer()
        self.decoder.reset()
        self._hello.clear()
        self._ser = ser
        return True

    def _close(self, reason: str) -> None:
        with self._write_lock:
            ser, self._ser = self._ser, None
            was = self.connected.is_set()
            self.connected.clear()
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()
        if was:
            self.stats.disconnects += 1
            self.log(f'link to {self.port} closed: {reason}')
            if self.on_disconnect is not None:
                self.on_disconnect(reason)

    def _read_some(self, ser: serial.Serial) -> bytes:
        n = ser.in_waiting
        return ser.read(n if n > 0 else 1)

    def _wait_boot(self, ser: serial.Serial) -> None:
        """Wait out the board reset: until HELLO or ``reset_wait_s``; frames are handed on."""
        deadline = time.monotonic() + self.reset_wait_s
        while not self._stop.is_set() and time.monotonic() < deadline:
            data = self._read_some(ser)
            if data:
                self._dispatch(data, wait_hello=True)
                if self._hello.is_set():
                    return

    def _dispatch(self, data: bytes, wait_hello: bool = False) -> None:
        t_rx = time.monotonic()
        for frame in self.decoder.feed(data):
            if isinstance(frame.payload, p.HelloFrame):
                self._hello.set()
            if wait_hello and not isinstance(frame.payload, p.HelloFrame):
                continue  # leftovers from before the reset
            self._guard(self.on_frame, frame, t_rx)

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._open():
                self._stop.wait(self.reconnect_period_s)
                continue
            ser = self._ser
            try:
                self._wait_boot(ser)
                if self._stop.is_set():
                    break
                self.connected.set()
                self.stats.connects += 1
                self.log(f'link to {self.port} up ({self.baud} baud)')
                if self.on_connect is not None:
                    self.on_connect()
                last_rx = next_hb = time.monotonic()
                while not self._stop.is_set():
                    data = self._read_some(ser)
                    now = time.monotonic()
                    if self.heartbeat_period_s > 0 and now >= next_hb:
                        next_hb = now + self.heartbeat_period_s
                        if self.send(p.HeartbeatFrame(round(now * 1e6) & 0xFFFFFFFF)) is not None:
                            self.stats.heartbeats_tx += 1
                    if data:
                        last_rx = now
                        self._dispatch(data)
                    elif self.link_timeout_s > 0 and now - last_rx > self.link_timeout_s:
                        self.stats.stale_timeouts += 1
                        self._close(f'no data for {self.link_timeout_s} s')
                        break
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial internals after the fd vanished (unplug).
                self._close(f'{type(exc).__name__}: {exc}')
            if not self._stop.is_set():
                self._stop.wait(self.reconnect_period_s)


def termios_error() -> type[Exception]:
    """termios.error (ptys reject some modem-control ioctls)."""
    import termios

    return termios.error
