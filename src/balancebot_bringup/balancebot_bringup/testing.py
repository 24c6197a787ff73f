"""Test helpers for real-rclpy node tests: a private Context per test, spinning, probes."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from balancebot_node_helpers import node_main

#: True when the tests run in CI (``.ci/run`` exports CI=true): missing tools fail, not skip.
IN_CI = os.environ.get('CI', '').lower() in ('1', 'true', 'yes')


def require(condition: bool, reason: str) -> None:
    """Skip the test when ``condition`` is false (a missing tool); fail instead in CI."""
    import pytest

    if condition:
        return
    if IN_CI:
        pytest.fail(f'{reason} (required in CI)')
    pytest.skip(reason)


#: Both executor kinds, for tests parametrized over them (``events`` first: the default).
EXECUTORS = node_main.EXECUTORS


#: A private Context + an executor, shut down afterwards (written once, in node_main).
ros_context = node_main.ros_context


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    """Spin until ``done()`` (True) or the timeout (False)."""
    return node_main.spin_until(executor, done, timeout_s, period_s=0.02)


def spin_for(executor: Any, seconds: float) -> None:
    """Spin for a fixed wall-clock time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def stamp_ns(header: Any) -> int:
    """Header stamp as integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class Probe:
    """A test node collecting messages per topic and publishing test inputs."""

    def __init__(self, context: Any, name: str = 'probe') -> None:
        from rclpy.node import Node

        self.node = Node(name, context=context)
        self.messages: dict[str, list[Any]] = {}
        self._pubs: dict[str, Any] = {}

    def listen(self, msg_type: Any, topic: str, qos: Any = None) -> list[Any]:
        """Collect ``topic`` into a list (returned; grows while spinning)."""
        from rclpy.qos import qos_profile_sensor_data

        box = self.messages.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append,
                                      qos if qos is not None else qos_profile_sensor_data)
        return box

    def publisher(self, msg_type: Any, topic: str, qos: Any = None) -> Any:
        """A publisher on ``topic`` (sensor-data QoS unless given)."""
        from rclpy.qos import qos_profile_sensor_data

        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(
                msg_type, topic, qos if qos is not None else qos_profile_sensor_data)
        return self._pubs[topic]

    def call(self, executor: Any, srv_type: Any, name: str, request: Any,
             timeout_s: float = 10.0) -> Any:
        """Call a service, spinning the executor (no spin_until_future_complete)."""
        client = self.node.create_client(srv_type, name)
        if not spin_until(executor, client.service_is_ready, timeout_s):
            msg = f'service {name} not available'
            raise TimeoutError(msg)
        future = client.call_async(request)
        if not spin_until(executor, future.done, timeout_s):
            msg = f'service {name} did not answer'
            raise TimeoutError(msg)
        return future.result()
