"""GraphEpisodeRunner stall detection with real rclpy, no graph: the first-answer allowance.

Joining an episode the plant already runs (autostart), the graph may still be matching its
endpoints (sample 0 answered ~3 s after the node names appear, measured): until the first
command the allowance is ``startup_timeout_s``, afterwards ``stall_timeout_s`` again.
A timer on the runner's own executor stands in for the plant and the fusion node; every test
runs on both executors (EventsExecutor, SingleThreadedExecutor).
"""

from __future__ import annotations

import time

import pytest
import rclpy
from balancebot_node_helpers.node_main import EXECUTORS, make_executor
from balancebot_tuner.graph_evaluation import (
    GraphEpisodeRunner,
    GraphEvaluationError,
    TuneSettings,
)

STALL_S = 0.3


@pytest.fixture(params=EXECUTORS)
def runner(request):
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('stall_test_runner', context=ctx)
    executor = make_executor(ctx, request.param)
    executor.add_node(node)
    settings = TuneSettings(stall_timeout_s=STALL_S, startup_timeout_s=30.0).check()
    try:
        yield GraphEpisodeRunner(node, executor, settings)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


def _script(runner, events):
    """Timers firing ``events`` [(delay_s, action)] once each on the runner's executor."""
    timers = []

    def once(action, box):
        def fire():
            box[0].cancel()
            action()
        return fire

    for delay, action in events:
        box = [None]
        box[0] = runner.node.create_timer(delay, once(action, box))
        timers.append(box[0])
    return timers


def _command(runner, stamp_ns):
    def act():
        runner.command[stamp_ns] = 0.0
        runner._last_progress = time.monotonic()
    return act


def _finish(runner):
    def act():
        runner.status = {'episode': 1, 'state': 'finished', 'k': 10}
    return act


def test_a_late_first_answer_is_waited_for_when_joining_a_running_episode(runner):
    runner.status = {'episode': 1, 'state': 'running', 'k': 0}
    # First command after 5 stall timeouts, then the episode ends shortly after.
    _script(runner, [(5 * STALL_S, _command(runner, 0)), (6 * STALL_S, _finish(runner))])
    assert runner._wait_episode_end(1, first_answer_s=30.0)
    assert 0 in runner.command


@pytest.mark.parametrize('first_answer_s', [None, 0.1])
def test_without_the_allowance_the_same_wait_is_a_stall(runner, first_answer_s):
    runner.status = {'episode': 1, 'state': 'running', 'k': 0}
    _script(runner, [(5 * STALL_S, _command(runner, 0)), (6 * STALL_S, _finish(runner))])
    with pytest.raises(GraphEvaluationError, match=f'episode 1 stalled: no sample for {STALL_S}'):
        runner._wait_episode_end(1, first_answer_s=first_answer_s)
    assert 0 not in runner.command


def test_after_the_first_answer_the_stall_timeout_applies_again(runner):
    runner.status = {'episode': 1, 'state': 'running', 'k': 0}
    _script(runner, [(STALL_S, _command(runner, 0))])     # answered, then silence
    with pytest.raises(GraphEvaluationError, match=f'no sample for {STALL_S} s'):
        runner._wait_episode_end(1, first_answer_s=30.0)
    assert 0 in runner.command
