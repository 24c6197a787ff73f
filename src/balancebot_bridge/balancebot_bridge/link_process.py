"""The serial link in its own OS process: a stalled ``publish()`` in the node cannot stop it.

rclpy holds the GIL inside ``Publisher.publish`` and Fast DDS can block there for ~0.3 s while it
matches a new reader (docs/serial-protocol.md, "Measured"); a link thread in the node's process
stops with it. :class:`LinkProcess` has the interface of :class:`balancebot_bridge.link.SerialLink`
(``start``, ``stop``, ``send``, ``flush``, ``connected``, ``stats``, ``decoder.stats``) but runs
the ``SerialLink`` (open, DTR reset, read, decode, reconnect, stale-link timeout, writes, seq
numbering, heartbeats, statistics) in a child process (``python -m
balancebot_bridge.link_process``, no ROS imported there) that talks to the node over a
``socketpair(AF_UNIX, SOCK_SEQPACKET)``:

* child -> node: every decoded frame (its raw bytes + the arrival time on CLOCK_MONOTONIC, the
  same clock in both processes), connect/disconnect events, log lines, the link and decoder
  counters every 0.1 s;
* node -> child: payloads to send (type + packed fields; the child numbers them), flush, quit.

Neither side ever blocks on the other: both write with ``MSG_DONTWAIT`` into socket buffers of
``IPC_BUFFER_BYTES`` (about 10 s of sensor frames); a message that does not fit is counted and
dropped (``ipc_dropped_to_node`` / ``ipc_dropped_to_link``). While the node is stalled the child
keeps reading the port (no pty/UART overflow, no stale-link timeout), so frames arrive late but
none is lost, and commands are delayed but the board keeps hearing a live link; the board's
hold mode covers the missing commands. If the node process dies the child sees EOF, sends PWM 0
and ARM 0 (motors off) and exits.

Shutdown belongs to the node: the child runs in its own session (``start_new_session``) and
ignores SIGINT, so a Ctrl-C in the terminal reaches only the node, whose ``destroy_node`` still
finds a live link for its PWM 0 / ARM 0. SIGTERM ends the child like a quit message. Whatever
ends the child (quit, EOF, SIGTERM, an exception), it sends PWM 0 and ARM 0 on the open port
before closing it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import asdict, fields
from typing import Any

from balancebot_bridge import protocol as p
from balancebot_bridge.link import FrameHandlerGuard, LinkStats, SerialLink, check_link_settings

IPC_BUFFER_BYTES = 1 << 19
STATS_PERIOD_S = 0.1
_T = struct.Struct('<d')


class _Decoder:
    """``decoder.stats`` of the child's StreamDecoder, mirrored in the node."""

    def __init__(self) -> None:
        self.stats = p.DecoderStats()


def _nb_send(sock: socket.socket, data: bytes) -> bool:
    try:
        sock.send(data, socket.MSG_DONTWAIT)
    except (BlockingIOError, InterruptedError):
        return False
    except OSError:
        return False
    return True


class LinkProcess:
    """SerialLink in a child process (module docstring); same interface as SerialLink."""

    def __init__(self, port: str, baud: int, on_frame: Callable[[p.Frame, float], None], *,
                 on_connect: Callable[[], None] | None = None,
                 on_disconnect: Callable[[str], None] | None = None,
                 reset_wait_s: float = 2.0, reconnect_period_s: float = 1.0,
                 link_timeout_s: float = 0.5, pulse_dtr: bool = True,
                 log: Callable[[str], None] | None = None,
                 heartbeat_period_s: float = 0.0) -> None:
        check_link_settings(baud, reset_wait_s, reconnect_period_s, link_timeout_s)
        self.port = port
        self.baud = baud
        self.on_frame = on_frame
        self.on_connect = on_connect
        self.on_disconnect = on_disconnect
        self.log = log or (lambda _msg: None)
        self._args = [port, str(baud), repr(reset_wait_s), repr(reconnect_period_s),
                      repr(link_timeout_s), str(int(pulse_dtr)), repr(heartbeat_period_s)]
        self.decoder = _Decoder()
        self.stats = LinkStats()
        self.connected = threading.Event()
        self.ipc_dropped_to_link = 0
        self.ipc_dropped_to_node = 0
        self.ipc_messages = 0
        self.child_pid: int | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._guard = FrameHandlerGuard(self.log)
        self._child_handler_errors = 0

    @property
    def frame_handler_errors(self) -> int:
        """Exceptions raised by ``on_frame`` (here and in the child); reading went on."""
        return self._guard.errors + self._child_handler_errors

    def start(self) -> None:
        """Start the child process and the thread that hands its frames to ``on_frame``."""
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        for s in (parent, child):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, IPC_BUFFER_BYTES)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, IPC_BUFFER_BYTES)
        env = dict(os.environ, PYTHONUNBUFFERED='1')
        self._proc = subprocess.Popen(
            [sys.executable, '-m', 'balancebot_bridge.link_process', str(child.fileno()),
             *self._args], pass_fds=(child.fileno(),), env=env, stdin=subprocess.DEVNULL,
            start_new_session=True)   # a terminal Ctrl-C goes to the node only
        child.close()
        self.child_pid = self._proc.pid
        self._sock = parent
        self._thread = threading.Thread(target=self._reader, name='link_ipc', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the child to stop (it closes the port), wait for it, stop the reader thread."""
        self._stop.set()
        if self._sock is not None:
            _nb_send(self._sock, b'Q')
        if self._proc is not None:
            try:
                self._proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=3.0)
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        if self._sock is not None:
            self._sock.close()
        if self.connected.is_set():
            self.connected.clear()
            if self.on_disconnect is not None:
                self.on_disconnect('stopped')

    def send(self, payload: p.Payload) -> int | None:
        """Queue one frame for the child (never blocks); None when the link is down or full."""
        sock = self._sock
        if sock is None or not self.connected.is_set():
            self.stats.tx_dropped += 1
            return None
        try:
            body = bytes([int(payload.TYPE)]) + payload.FMT.pack(*payload.fields())
        except struct.error as exc:
            msg = f'{type(payload).__name__} field out of range: {payload!r} ({exc})'
            raise p.ProtocolError(msg) from None
        if not _nb_send(sock, b'P' + body):
            self.ipc_dropped_to_link += 1
            self.stats.tx_dropped += 1
            return None
        return 0

    def flush(self) -> None:
        """Ask the child to flush the port (best effort, does not wait)."""
        if self._sock is not None:
            _nb_send(self._sock, b'F')

    def _reader(self) -> None:
        sock = self._sock
        assert sock is not None
        sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                msg = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if not msg:
                break   # the child exited
            self.ipc_messages += 1
            kind, body = msg[:1], msg[1:]
            if kind == b'F':
                (t_rx,) = _T.unpack_from(body)
                try:
                    frame = p.parse_raw(body[_T.size:])
                except p.ProtocolError:
                    continue   # checked by the child already: cannot happen
                self._guard(self.on_frame, frame, t_rx)
            elif kind == b'S':
                data = json.loads(body)
                for f in fields(LinkStats):
                    if f.name != 'tx_dropped':   # the node's own drops are added below
                        setattr(self.stats, f.name, data['link'][f.name])
                self.stats.tx_dropped = data['link']['tx_dropped'] + self.ipc_dropped_to_link
                for f in fields(p.DecoderStats):
                    setattr(self.decoder.stats, f.name, data['decoder'][f.name])
                self.ipc_dropped_to_node = data['ipc_dropped']
                self._child_handler_errors = data['handler_errors']
            elif kind == b'C':
                self.connected.set()
                if self.on_connect is not None:
                    self.on_connect()
            elif kind == b'D':
                was = self.connected.is_set()
                self.connected.clear()
                if was and self.on_disconnect is not None:
                    self.on_disconnect(body.decode(errors='replace'))
            elif kind == b'L':
                self.log(body.decode(errors='replace'))
        if self.connected.is_set() and not self._stop.is_set():
            self.connected.clear()
            if self.on_disconnect is not None:
                self.on_disconnect('link process exited')


# ------------------------------------------------------------------------------------ child
def _raise_exit(signum: int, _frame: Any) -> None:
    raise SystemExit(128 + signum)


def child_main(argv: list[str] | None = None) -> int:
    """The child: a SerialLink whose frames and events go to the node over the socket."""
    ap = argparse.ArgumentParser(prog='balancebot_bridge.link_process')
    ap.add_argument('fd', type=int)
    ap.add_argument('port')
    ap.add_argument('baud', type=int)
    ap.add_argument('reset_wait_s', type=float)
    ap.add_argument('reconnect_period_s', type=float)
    ap.add_argument('link_timeout_s', type=float)
    ap.add_argument('pulse_dtr', type=int)
    ap.add_argument('heartbeat_period_s', type=float)
    a = ap.parse_args(argv)
    # The node owns shutdown (module docstring): SIGINT is ignored, SIGTERM unwinds to the
    # ``finally`` below (motors off) instead of killing the process on the spot.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _raise_exit)
    sock = socket.socket(fileno=a.fd)
    dropped = [0]
    last_sensor_seq = [0]

    def up(data: bytes) -> None:
        if not _nb_send(sock, data):
            dropped[0] += 1

    def on_frame(frame: p.Frame, t_rx: float) -> None:
        if isinstance(frame.payload, p.SensorFrame):
            last_sensor_seq[0] = frame.seq
        up(b'F' + _T.pack(t_rx) + p.pack_raw(frame.payload, frame.seq))

    link = SerialLink(a.port, a.baud, on_frame, on_connect=lambda: up(b'C'),
                      on_disconnect=lambda reason: up(b'D' + reason.encode()),
                      reset_wait_s=a.reset_wait_s, reconnect_period_s=a.reconnect_period_s,
                      link_timeout_s=a.link_timeout_s, pulse_dtr=bool(a.pulse_dtr),
                      log=lambda m: up(b'L' + m.encode()),
                      heartbeat_period_s=a.heartbeat_period_s)
    stop = threading.Event()

    def report() -> None:
        while not stop.wait(STATS_PERIOD_S):
            up(b'S' + json.dumps({'link': asdict(link.stats),
                                  'decoder': asdict(link.decoder.stats),
                                  'ipc_dropped': dropped[0],
                                  'handler_errors': link.frame_handler_errors}).encode())

    threading.Thread(target=report, name='link_stats', daemon=True).start()
    link.start()
    sock.settimeout(0.5)
    try:
        while True:
            try:
                msg = sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                msg = b''
            if not msg or msg[:1] == b'Q':
                break
            if msg[:1] == b'P':
                cls: Any = p.PAYLOAD_CLASSES.get(msg[1])
                if cls is not None and len(msg) - 2 == cls.FMT.size:
                    link.send(cls.from_fields(cls.FMT.unpack(msg[2:])))
            elif msg[:1] == b'F':
                link.flush()
    finally:
        # Motors off whatever the reason (quit, node gone, SIGTERM, an exception): the node's
        # own stop frames, when it sent any, are already written; these repeat them.
        with contextlib.suppress(Exception):
            for _ in range(2):
                link.send(p.PwmFrame(0, 0, last_sensor_seq[0]))
                link.send(p.ArmFrame(0))
            link.flush()
        stop.set()
        with contextlib.suppress(Exception):
            link.stop()
        sock.close()
    return 0


if __name__ == '__main__':
    sys.exit(child_main())
