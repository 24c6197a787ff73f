"""The Jazzy ``main()`` idiom, the executor choice and the spin loops, written once for all nodes.

Executor: every balancebot node process spins on rclpy's ``rclpy.experimental.EventsExecutor``
(``events``, the default) or on the stock ``SingleThreadedExecutor`` (``single``). The choice is
``executor=`` where a function takes it, else the environment variable ``BALANCEBOT_EXECUTOR``
(``events`` | ``single``), else ``events``. The stock executor rebuilds its wait set of every
entity before each callback; the events executor dispatches from rmw listener callbacks (measured
in ``bench/graph.py``, figures in docs/realtime.md).
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

#: The executor kinds: rclpy's experimental ``EventsExecutor`` and ``SingleThreadedExecutor``.
EXECUTORS = ('events', 'single')
#: Environment variable that picks the executor of every node process (and runner) by default.
EXECUTOR_ENV = 'BALANCEBOT_EXECUTOR'
DEFAULT_EXECUTOR = 'events'


class ExecutorChoiceError(ValueError):
    """An executor kind (argument or ``BALANCEBOT_EXECUTOR``) that is not one of EXECUTORS."""


def executor_kind(kind: str | None = None) -> str:
    """``kind`` if given, else ``$BALANCEBOT_EXECUTOR``, else ``events``; checked."""
    source = 'executor'
    if kind is None:
        kind = os.environ.get(EXECUTOR_ENV, '').strip() or DEFAULT_EXECUTOR
        source = EXECUTOR_ENV
    if kind not in EXECUTORS:
        msg = f'{source} must be one of {EXECUTORS}, got {kind!r}'
        raise ExecutorChoiceError(msg)
    return kind


def make_executor(context: Any = None, kind: str | None = None) -> Any:
    """A new executor of ``executor_kind(kind)`` on ``context`` (None: the default context)."""
    kind = executor_kind(kind)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def run_node(factory: Callable[[], Any], args: list[str] | None = None,
             executor: str | None = None,
             before_destroy: Callable[[Any], None] | None = None) -> None:
    """``rclpy.init``; spin the node ``factory()`` builds; clean shutdown on Ctrl-C or SIGTERM.

    ``try: spin / except (KeyboardInterrupt, ExternalShutdownException) / finally:
    destroy_node(); rclpy.try_shutdown()``, on the executor of :func:`executor_kind`
    (``executor`` or ``$BALANCEBOT_EXECUTOR``); ``before_destroy(node)`` runs first in the
    ``finally`` (e.g. stop a worker thread). rclpy is imported here so that importing the module
    that defines ``main`` never needs it.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    kind = executor_kind(executor)
    rclpy.init(args=args)
    node = None
    spinner = None
    try:
        node = factory()
        spinner = make_executor(kind=kind)
        spinner.add_node(node)
        # What exists now (modules, the node, its cores) lives for the whole run: freeze it out
        # of the cyclic GC, so that generation-2 collections scan only newer objects (without
        # this, gen-2 pauses of up to 86 ms were measured in the HIL nodes: late commands).
        gc.collect()
        gc.freeze()
        spin_forever(spinner)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not is_shutdown_race(exc):
            raise
    finally:
        if node is not None and before_destroy is not None:
            before_destroy(node)
        if spinner is not None:
            if node is not None:
                spinner.remove_node(node)
            spinner.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


#: Longest single wait of :func:`spin_forever` on an EventsExecutor, s (any finite value works).
EVENTS_SPIN_SLICE_S = 1.0


def spin_forever(executor: Any) -> None:
    """Spin until the context is shut down (SIGINT/SIGTERM: ExternalShutdownException) or a raise.

    An EventsExecutor is never spun without a timeout: in rclpy 7.1.6 ``EventsExecutor.spin()``
    (and ``spin_once()``/``spin_until_future_complete()`` without ``timeout_sec``) waits on its
    events queue until ``steady_clock::time_point::max()``; the wheel's inlined
    ``condition_variable::wait_until`` converts that deadline to the system clock, the sum
    overflows into the past, and the wait returns at once: a busy loop that holds the queue
    mutex, so the rmw listener callbacks, the timer thread and ``Stop()`` (the shutdown
    handler) starve - no subscription, timer or service callback ever runs and SIGINT cannot
    stop the process (the multi-process lockstep graph stuck at k = 0; docs/realtime.md). A
    finite deadline converts fine, so this loops ``spin_until_future_complete`` on a future
    that never completes, ``EVENTS_SPIN_SLICE_S`` at a time; each slice dispatches every
    event that arrives in it (unlike ``spin_once``, which returns after one callback).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    if is_events_executor(executor):
        # A slice usually raises ExternalShutdownException once the context is down; when the
        # signal lands between slices it just returns, so the loop also checks the context
        # (seen in CI: a node kept slicing after SIGINT and never exited).
        context = getattr(executor, 'context', None)
        while rclpy.ok(context=context):
            spin_slice(executor, EVENTS_SPIN_SLICE_S)
    else:
        executor.spin()   # SingleThreadedExecutor: returns once the context is down
    raise ExternalShutdownException


def is_events_executor(executor: Any) -> bool:
    """True for rclpy's experimental EventsExecutor (a C++ class, not an rclpy Executor)."""
    from rclpy.executors import Executor

    return not isinstance(executor, Executor) and hasattr(executor, 'spin_until_future_complete')


def spin_slice(executor: Any, seconds: float) -> None:
    """Dispatch callbacks for up to ``seconds`` (finite): the throughput loop of a runner.

    EventsExecutor: every event of the slice (``spin_until_future_complete`` on a future that
    never completes; see :func:`spin_forever` for why never without a timeout); it returns at
    the first moment after the deadline with no event queued, so a flat-out lockstep graph in
    the same executor keeps it until the graph is quiet. Any other executor:
    ``spin_once(seconds)`` (at most one callback).
    """
    if is_events_executor(executor):
        from rclpy.task import Future

        executor.spin_until_future_complete(Future(), timeout_sec=seconds)
    else:
        executor.spin_once(timeout_sec=seconds)


def is_shutdown_race(exc: BaseException, context: Any = None) -> bool:
    """True when ``exc`` is rclpy failing because its context was shut down under it.

    SIGINT/SIGTERM shut the context down from rclpy's signal handler; an executor that is just
    building its next wait set then raises ``RCLError: failed to initialize wait set: the given
    context is not valid`` instead of ExternalShutdownException (seen once in CI, exit code 1
    on a clean stop). The EventsExecutor keeps dispatching its queue for a moment after the
    signal: a callback then fails to publish (``publisher's context is invalid``) or the executor
    fails to hand a taken message to Python (``RuntimeError: Unable to convert call argument``;
    both seen in test_node_main_executors). Anything else, or a context still valid, is a real
    error.
    """
    import rclpy

    text = str(exc)
    if not any(s in text for s in SHUTDOWN_RACE_MESSAGES):
        return False
    # The executor can see the context invalid a moment before rclpy.ok() turns False (the
    # signal handler is still shutting down: seen in CI); give the shutdown a second to land.
    end = time.monotonic() + SHUTDOWN_RACE_WAIT_S
    while rclpy.ok(context=context):
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


#: How long :func:`is_shutdown_race` waits for a shutdown in progress to show, s.
SHUTDOWN_RACE_WAIT_S = 1.0


#: What rclpy raises when the context was shut down under a running executor (is_shutdown_race).
SHUTDOWN_RACE_MESSAGES = ('context is not valid', 'context is invalid',
                          'Unable to convert call argument')


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float, *,
               period_s: float = 0.05, check: Callable[[], None] | None = None) -> bool:
    """``executor.spin_once(period_s)`` until ``done()`` (True) or ``timeout_s`` wall s (False).

    The fast pattern for service calls and waits here: ``spin_until_future_complete`` costs
    ~17 ms per call on this machine, this loop well under 1 ms. ``check()``, when given, runs
    before every round and may raise (e.g. a cancel request).
    """
    end = time.monotonic() + timeout_s
    while not done():
        if check is not None:
            check()
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=period_s)
    return True


def trigger_callback(action: Callable[[], Any], message: str) -> Callable[[Any, Any], Any]:
    """A std_srvs/Trigger service callback: run ``action()``, answer success with ``message``.

    For the nodes' ``~/reset`` services (``node.create_service(Trigger, '~/reset', ...)``).
    """
    def on_trigger(request: Any, response: Any) -> Any:
        del request
        action()
        response.success = True
        response.message = message
        return response
    return on_trigger


@contextmanager
def ros_context(executor: str | None = None) -> Iterator[tuple[Any, Any]]:
    """A private ``Context`` + an executor (tests; nodes and context shut down afterwards).

    ``executor``: ``events`` | ``single``; None takes ``$BALANCEBOT_EXECUTOR`` (else events).
    """
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx, executor)
    try:
        yield ctx, ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
