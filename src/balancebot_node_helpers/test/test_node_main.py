"""The shared spin loop of balancebot_node_helpers.node_main (a fake executor: no ROS needed)."""

from __future__ import annotations

import pytest
from balancebot_node_helpers.node_main import spin_until


class _Executor:
    """Counts spin_once calls and records the timeouts it was given."""

    def __init__(self) -> None:
        self.spins = 0
        self.timeouts: list[float] = []

    def spin_once(self, timeout_sec: float) -> None:
        self.spins += 1
        self.timeouts.append(timeout_sec)


@pytest.mark.parametrize('rounds', [0, 1, 5])
def test_spins_until_done(rounds):
    ex = _Executor()
    assert spin_until(ex, lambda: ex.spins >= rounds, 10.0, period_s=0.01) is True
    assert ex.spins == rounds
    assert set(ex.timeouts) <= {0.01}


def test_timeout_returns_false():
    ex = _Executor()
    assert spin_until(ex, lambda: False, 0.0) is False
    assert ex.spins == 0


def test_check_runs_every_round_and_may_raise():
    ex = _Executor()
    calls = []

    def check() -> None:
        calls.append(ex.spins)
        if ex.spins == 3:
            msg = 'cancelled'
            raise RuntimeError(msg)

    with pytest.raises(RuntimeError, match='cancelled'):
        spin_until(ex, lambda: False, 10.0, check=check)
    assert calls == [0, 1, 2, 3]


def test_shutdown_race_is_recognised_only_on_a_shut_down_context():
    """The RCLError rclpy raises when SIGINT shuts the context down under a spinning executor."""
    import rclpy
    from balancebot_node_helpers.node_main import is_shutdown_race
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('shutdown_race_probe', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    race = RuntimeError('failed to initialize wait set: the given context is not valid, either '
                        'rcl_init() was not called or rcl_shutdown() was called.')
    assert not is_shutdown_race(race, ctx)          # context still valid: a real error
    rclpy.shutdown(context=ctx)
    assert not is_shutdown_race(ValueError('bad parameter'), ctx)
    # What the executor raises on the next round once the context is gone (the CI crash).
    with pytest.raises(Exception, match='context is not valid') as info:
        executor.spin_once(timeout_sec=0.0)
    assert is_shutdown_race(info.value, ctx)
    node.destroy_node()
