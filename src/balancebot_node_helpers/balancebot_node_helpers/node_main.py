"""The Jazzy ``main()`` idiom and the spin loop, written once for every balancebot package."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from typing import Any


def run_node(factory: Callable[[], Any], args: list[str] | None = None) -> None:
    """``rclpy.init``; spin the node ``factory()`` builds; clean shutdown on Ctrl-C or SIGTERM.

    ``try: spin / except (KeyboardInterrupt, ExternalShutdownException) / finally:
    destroy_node(); rclpy.try_shutdown()``. rclpy is imported here so that importing the module
    that defines ``main`` never needs it.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        # What exists now (modules, the node, its cores) lives for the whole run: freeze it out
        # of the cyclic GC, so that generation-2 collections scan only newer objects (without
        # this, gen-2 pauses of up to 86 ms were measured in the HIL nodes: late commands).
        gc.collect()
        gc.freeze()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not is_shutdown_race(exc):
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def is_shutdown_race(exc: BaseException, context: Any = None) -> bool:
    """True when ``exc`` is rclpy failing because its context was shut down under it.

    SIGINT/SIGTERM shut the context down from rclpy's signal handler; an executor that is just
    building its next wait set then raises ``RCLError: failed to initialize wait set: the given
    context is not valid`` instead of ExternalShutdownException (seen once in CI, exit code 1
    on a clean stop). Anything else, or a context still valid, is a real error.
    """
    import rclpy

    return not rclpy.ok(context=context) and 'context is not valid' in str(exc)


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
