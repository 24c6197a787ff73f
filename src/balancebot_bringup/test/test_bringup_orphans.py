"""A runner killed by SIGKILL leaves no node process behind (parent death signal)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

from balancebot_bringup.graph import GraphConfig, build_graph
from balancebot_bringup.runners import MultiProcessRunner, executable_path

RUNNER_SCRIPT = """
import time
import rclpy
from rclpy.context import Context
from balancebot_bringup.graph import GraphConfig, build_graph
from balancebot_bringup.runners import MultiProcessRunner, make_executor, wait_for_nodes
specs = [s for s in build_graph(GraphConfig(controller='lqr')) if s.name == 'imu_filter']
runner = MultiProcessRunner(specs).start()
context = Context()
rclpy.init(context=context)
probe = rclpy.create_node('orphan_probe', context=context)
executor = make_executor(context)
executor.add_node(probe)
# Killed only once the node is up (its ~/reset service exists): a SIGTERM during rclpy.init is
# a different question (the node's own start-up), not the runner's.
assert wait_for_nodes(probe, executor, ['imu_filter'], 120.0, runner.dead), runner.dead()
print(runner.procs['imu_filter'].pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            state = f.read().rsplit(')', 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != 'Z'


def _cmdline(pid: int) -> bytes:
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return f.read()
    except FileNotFoundError:
        return b''


def test_death_prefix_wraps_the_node_command(tmp_path):
    specs = [s for s in build_graph(GraphConfig(controller='lqr')) if s.name == 'imu_filter']
    cmd = MultiProcessRunner(specs, log_dir=tmp_path).command(specs[0])
    assert cmd[:3] == [shutil.which('setpriv'), '--pdeathsig', 'TERM']
    assert cmd[3] == str(executable_path(specs[0].package, specs[0].executable))
    assert cmd[4:6] == ['--ros-args', '-r']


def test_killed_runner_takes_its_nodes_down():
    runner = subprocess.Popen([sys.executable, '-c', RUNNER_SCRIPT], stdout=subprocess.PIPE,
                              env=os.environ.copy(), start_new_session=True)
    node_pid = None
    try:
        node_pid = int(runner.stdout.readline())
        assert _alive(node_pid)
        assert b'setpriv' not in _cmdline(node_pid)
        runner.send_signal(signal.SIGKILL)
        runner.wait(timeout=10)
        end = time.monotonic() + 60.0
        while _alive(node_pid) and time.monotonic() < end:
            time.sleep(0.1)
        assert not _alive(node_pid), 'node process survived its killed runner'
    finally:
        if runner.poll() is None:
            runner.kill()
        if node_pid is not None and _alive(node_pid):
            os.kill(node_pid, signal.SIGKILL)
