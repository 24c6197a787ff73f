"""The HIL runner's service calls survive a lost answer (fakes: no ROS, no board).

Fast DDS drops a service response when the client's response reader has not matched on the
server within 100 ms (rmw_fastrtps#467): CI once waited out a 200 s run on one lost arm answer.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest

from balancebot_bringup import hil


class FakeFuture:
    def __init__(self, answer_at: float | None, result: object, clock) -> None:
        self._answer_at, self._result, self._clock = answer_at, result, clock

    def done(self) -> bool:
        return self._answer_at is not None and self._clock() >= self._answer_at

    def result(self) -> object:
        return self._result


class FakeClient:
    """Answers are lost for the first ``lost`` calls, then come back after ``delay_s``."""

    def __init__(self, clock, lost: int, delay_s: float = 0.01, success: bool = True) -> None:
        self._clock, self.lost, self.delay_s, self.success = clock, lost, delay_s, success
        self.calls = 0
        self.removed: list[FakeFuture] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, _request: object) -> FakeFuture:
        self.calls += 1
        answer_at = None if self.calls <= self.lost else self._clock() + self.delay_s
        return FakeFuture(answer_at, SimpleNamespace(success=self.success), self._clock)

    def remove_pending_request(self, future: FakeFuture) -> None:
        self.removed.append(future)


@pytest.fixture
def fake_time(monkeypatch):
    """time.monotonic in hil advances 0.02 s per spin_once: a fake clock and executor."""
    now = [1000.0]
    monkeypatch.setattr(hil.time, 'monotonic', lambda: now[0])

    def spin_once(timeout_sec: float = 0.0) -> None:
        now[0] += timeout_sec

    return lambda: now[0], SimpleNamespace(spin_once=spin_once)


@pytest.mark.parametrize('lost', [0, 1, 3])
def test_a_lost_answer_is_asked_again_after_one_attempt(fake_time, lost: int) -> None:
    clock, executor = fake_time
    client = FakeClient(clock, lost=lost)
    start = clock()
    result = hil._call_idempotent(executor, client, object(), end=start + 60.0, attempt_s=2.0)
    assert result is not None and result.success
    assert client.calls == lost + 1 and len(client.removed) == lost
    # Each lost answer cost one attempt, not the whole budget.
    assert clock() - start == pytest.approx(2.02 * lost + 0.02, abs=0.03)  # spins of 0.02 s


def test_no_answer_at_all_gives_none_at_the_end(fake_time) -> None:
    clock, executor = fake_time
    client = FakeClient(clock, lost=10**6)
    start = clock()
    assert hil._call_idempotent(executor, client, object(), end=start + 7.0, attempt_s=2.0) is None
    assert client.calls == 4 and clock() == pytest.approx(start + 7.0, abs=0.05)


def test_a_dead_graph_stops_the_calls(fake_time) -> None:
    clock, executor = fake_time
    client = FakeClient(clock, lost=10**6)
    deaths = itertools.chain([{}] * 3, itertools.repeat({'serial_bridge': -9}))
    result = hil._call_idempotent(executor, client, object(), end=clock() + 60.0,
                                  dead=lambda: next(deaths), attempt_s=2.0)
    assert result is None and client.calls == 3


def test_arm_retries_a_lost_answer_and_reports_armed(fake_time) -> None:
    pytest.importorskip('std_srvs')
    clock, executor = fake_time
    client = FakeClient(clock, lost=1)
    node = SimpleNamespace(create_client=lambda *_a: client, destroy_client=lambda _c: None)
    assert hil._arm_bridge(node, executor, end=clock() + 60.0)
    assert client.calls == 2


def test_arm_keeps_asking_while_the_bridge_refuses(fake_time) -> None:
    pytest.importorskip('std_srvs')
    clock, executor = fake_time
    client = FakeClient(clock, lost=0, success=False)
    node = SimpleNamespace(create_client=lambda *_a: client, destroy_client=lambda _c: None)
    assert not hil._arm_bridge(node, executor, end=clock() + 1.0)
    assert client.calls > 3


class _Recorder:
    def __init__(self) -> None:
        self.subscriptions: dict[str, object] = {}

    def matched(self, _topics: object) -> bool:
        return True


def _plant_node(client: FakeClient) -> SimpleNamespace:
    return SimpleNamespace(create_client=lambda *_a: client, destroy_client=lambda _c: None,
                           resolve_topic_name=lambda t: t)


def test_a_lost_plant_reset_answer_counts_once_the_episode_runs(fake_time, monkeypatch):
    """The recorded episode's plant/reset is sent ONCE (a second would restart it)."""
    pytest.importorskip('std_srvs')
    from balancebot_bringup import runners
    from balancebot_node_helpers import node_main

    clock, executor = fake_time
    monkeypatch.setattr(node_main.time, 'monotonic', clock)
    client = FakeClient(clock, lost=1)
    start = clock()
    running = lambda: clock() > start + 1.0   # noqa: E731  the plant's status: running after 1 s
    runners.start_held_plant(_plant_node(client), executor, _Recorder(), 30.0, lambda: {},
                             started=running)
    assert client.calls == 1 and len(client.removed) == 1


def test_a_lost_plant_reset_answer_without_a_running_episode_fails(fake_time, monkeypatch):
    pytest.importorskip('std_srvs')
    from balancebot_bringup import runners
    from balancebot_node_helpers import node_main

    clock, executor = fake_time
    monkeypatch.setattr(node_main.time, 'monotonic', clock)
    client = FakeClient(clock, lost=1)
    with pytest.raises(runners.RunnerError, match='did not start the recorded episode'):
        runners.start_held_plant(_plant_node(client), executor, _Recorder(), 5.0, lambda: {},
                                 started=lambda: False)
    assert client.calls == 1
