"""The shared spin loop of balancebot_sim.node_main (a fake executor: no ROS needed)."""

from __future__ import annotations

import pytest
from balancebot_sim.node_main import spin_until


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
