"""The Jazzy ``main()`` idiom, written once for every balancebot node executable."""

from __future__ import annotations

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
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
