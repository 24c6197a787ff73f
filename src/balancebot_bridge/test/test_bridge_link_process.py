"""The serial link in its own process keeps the board link alive through a stall of the node.

The simulated board runs in another process (``python -m balancebot_bridge.sim_board``), the
bridge node in this one. The test freezes every thread of this process for 1.5 s with the GIL
held (what a ``publish()`` blocked inside Fast DDS does to the bridge, docs/serial-protocol.md):
with ``link_process: true`` the child process keeps reading the port, so afterwards no board
frame is missing, the link was never dropped and its heartbeats kept reaching the board (the
SENSOR frames' HOST_ALIVE bit never dropped). With the in-process link thread the same freeze
stops the heartbeats: the board reports the host silent (figures printed, for comparison).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from balancebot_bridge.bridge_node import SerialBridgeNode  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

pytestmark = pytest.mark.ros
STALL_S = 1.5


def _freeze_process(seconds: float) -> None:
    """Hold the GIL for ``seconds``: no other thread of this process runs meanwhile."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(100.0)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(old)


@pytest.mark.parametrize('in_process', [False, True], ids=['link_process', 'link_thread'])
def test_node_stall_does_not_silence_the_link(tmp_path: Path, in_process: bool) -> None:
    link = tmp_path / 'ttyBB0'
    board = subprocess.Popen([sys.executable, '-m', 'balancebot_bridge.sim_board', '--scenario',
                              'case1', '--link', str(link)], stdout=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    bridge = None
    try:
        assert 'simulated board on' in board.stdout.readline()
        bridge = SerialBridgeNode(context=context, parameter_overrides=[
            Parameter('port', value=str(link)), Parameter('reset_wait_s', value=0.3),
            Parameter('link_timeout_s', value=0.5),
            Parameter('link_process', value=not in_process)])
        executor.add_node(bridge)

        def spin_until(done, timeout_s: float) -> bool:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and not done():
                executor.spin_once(timeout_sec=0.02)
            return done()

        assert spin_until(lambda: bridge.link_statistics()['sensor_frames'] >= 50, 20.0)
        before = bridge.link_statistics()
        _freeze_process(STALL_S)
        spin_until(lambda: False, 1.0)
        after = bridge.link_statistics()
        got = after['sensor_frames'] - before['sensor_frames']
        lost = after['dropped_seq'] - before['dropped_seq']
        silent = after['board_host_silent_events'] - before['board_host_silent_events']
        print(f'{"thread" if in_process else "process"} link, {STALL_S} s freeze of the node: '
              f'{got} SENSOR frames received over {STALL_S + 1.0:.1f} s, {lost} lost, '
              f'disconnects {after["disconnects"] - before["disconnects"]}, overflows '
              f'{after["other_decode_errors"] - before["other_decode_errors"]}, the board heard '
              f'no heartbeat for 0.5 s {silent} time(s)')
        if not in_process:
            assert after['link_process_pid'] > 0
            assert lost == 0 and after['disconnects'] == before['disconnects']
            assert after['rejected_frames'] == before['rejected_frames']
            assert got >= 150   # the frames of the freeze arrived after it, none missing
            # The link kept sending heartbeats: the board never saw the host go silent.
            assert before['board_host_silent_events'] == 0 and silent == 0
    finally:
        if bridge is not None:
            executor.remove_node(bridge)
            bridge.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
        board.terminate()
        board.wait(timeout=10)
