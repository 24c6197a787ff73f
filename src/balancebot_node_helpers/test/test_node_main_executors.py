"""run_node and the spin loops on both executors, with real rclpy (EventsExecutor and single).

A node process (spin_probe_node.py, started through ``run_node`` with ``BALANCEBOT_EXECUTOR``)
must run its timers (STEADY_TIME and ROS clock), subscriptions, services and parameter callbacks,
and stop cleanly (exit 0, node destroyed) on SIGINT and on SIGTERM. rclpy 7.1.6's
``EventsExecutor.spin()`` runs none of these (docs/realtime.md): these tests fail on it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from balancebot_node_helpers import node_main

PROBE = Path(__file__).with_name('spin_probe_node.py')


@pytest.fixture
def ros():
    """A private context with one executor of each kind available (the test side)."""
    ctx = Context()
    rclpy.init(context=ctx)
    made = []

    def executor(kind):
        ex = node_main.make_executor(ctx, kind)
        made.append(ex)
        return ex

    try:
        yield ctx, executor
    finally:
        for ex in made:
            for node in list(ex.get_nodes()):
                ex.remove_node(node)
                node.destroy_node()
            ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


def test_executor_choice_from_argument_environment_and_default(monkeypatch):
    monkeypatch.delenv(node_main.EXECUTOR_ENV, raising=False)
    assert node_main.executor_kind() == 'events'
    monkeypatch.setenv(node_main.EXECUTOR_ENV, 'single')
    assert node_main.executor_kind() == 'single'
    assert node_main.executor_kind('events') == 'events'      # the argument wins
    monkeypatch.setenv(node_main.EXECUTOR_ENV, 'multi')
    with pytest.raises(node_main.ExecutorChoiceError, match=r"BALANCEBOT_EXECUTOR.*'multi'"):
        node_main.executor_kind()
    with pytest.raises(node_main.ExecutorChoiceError, match=r"executor must be one of.*'fast'"):
        node_main.executor_kind('fast')


@pytest.mark.parametrize('kind', node_main.EXECUTORS)
def test_make_executor_builds_the_kind_asked_for(ros, kind):
    _ctx, executor = ros
    ex = executor(kind)
    assert type(ex).__name__ == {'events': 'EventsExecutor', 'single': 'SingleThreadedExecutor'}[
        kind]
    assert node_main.is_events_executor(ex) is (kind == 'events')


@pytest.mark.parametrize('kind', node_main.EXECUTORS)
def test_spin_forever_runs_timers_and_ends_on_context_shutdown(ros, kind):
    """The process loop: a STEADY_TIME timer runs until a callback shuts the context down."""
    from rclpy.clock import Clock, ClockType
    from rclpy.executors import ExternalShutdownException

    ctx, executor = ros
    ex = executor(kind)
    node = Node('spin_forever_probe', context=ctx)
    ticks = []

    def tick():
        ticks.append(time.monotonic())
        if len(ticks) == 5:
            ctx.try_shutdown()

    node.create_timer(0.01, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    ex.add_node(node)
    with pytest.raises(ExternalShutdownException):
        node_main.spin_forever(ex)
    assert len(ticks) == 5
    ex.remove_node(node)
    node.destroy_node()


@pytest.mark.parametrize('kind', node_main.EXECUTORS)
def test_spin_slice_dispatches_every_ready_callback_of_the_slice(ros, kind):
    ctx, executor = ros
    ex = executor(kind)
    node = Node('spin_slice_probe', context=ctx)
    ticks = []
    node.create_timer(0.005, lambda: ticks.append(1))
    ex.add_node(node)
    end = time.monotonic() + 10.0
    while len(ticks) < 3 and time.monotonic() < end:
        node_main.spin_slice(ex, 0.05)
    assert len(ticks) >= 3
    ex.remove_node(node)
    node.destroy_node()


def _start_probe(kind, tmp_path):
    env = dict(os.environ, **{node_main.EXECUTOR_ENV: kind})
    log = (tmp_path / f'probe-{kind}.log').open('wb')
    proc = subprocess.Popen([sys.executable, str(PROBE)], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    return proc, log


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('kind', node_main.EXECUTORS)
def test_node_process_serves_timers_topics_services_parameters_and_stops_cleanly(
        ros, tmp_path, kind, sig):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64, String
    from std_srvs.srv import Trigger

    ctx, executor = ros
    ex = executor('single')     # the test side: the stock executor, independent of `kind`
    client_node = Node('spin_probe_client', context=ctx)
    ticks, outs = [], []
    client_node.create_subscription(String, 'spin_probe/ticks',
                                    lambda m: ticks.append(json.loads(m.data)), 10)
    client_node.create_subscription(Float64, 'spin_probe/out', lambda m: outs.append(m.data),
                                    10)
    pub = client_node.create_publisher(Float64, 'spin_probe/in', 10)
    which = client_node.create_client(Trigger, 'spin_probe/which')
    params = client_node.create_client(SetParameters, 'spin_probe/set_parameters')
    ex.add_node(client_node)

    def call(client, request):
        # Both requests are idempotent; Fast DDS drops an answer whose reader was not matched on
        # the server within 100 ms (rmw_fastrtps#467, lost once in a fresh-clone CI run), so an
        # unanswered request is sent again.
        assert node_main.spin_until(ex, client.service_is_ready, 60.0)
        for _ in range(4):
            future = client.call_async(request)
            if node_main.spin_until(ex, future.done, 5.0):
                return future.result()
            client.remove_pending_request(future)
        pytest.fail(f'no answer from {client.service_name} in 4 attempts of 5 s')

    def set_gain(value):
        req = SetParameters.Request(parameters=[Parameter('gain', value=value)
                                                .to_parameter_msg()])
        return call(params, req).results[0]

    proc, log = _start_probe(kind, tmp_path)
    try:
        # Service: and it names the executor the process really spins on.
        expected = {'events': 'EventsExecutor', 'single': 'SingleThreadedExecutor'}[kind]
        assert call(which, Trigger.Request()).message == expected
        # Timers on both clocks keep firing.
        assert node_main.spin_until(
            ex, lambda: bool(ticks) and min(ticks[-1].values()) >= 10, 30.0), ticks[-1:]
        # Parameter callback: a rejected value changes nothing, an accepted one is used.
        bad = set_gain(-1.0)
        assert not bad.successful and 'gain must be >= 0' in bad.reason
        assert set_gain(3.0).successful

        def answered():
            pub.publish(Float64(data=2.0))
            return 6.0 in outs
        assert node_main.spin_until(ex, answered, 30.0, period_s=0.1), outs[-5:]
    finally:
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            code = proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        log.close()
    text = (tmp_path / f'probe-{kind}.log').read_text(errors='replace')
    assert code == 0, text[-2000:]
    assert 'before_destroy spin_probe' in text and 'clean exit' in text, text[-2000:]
