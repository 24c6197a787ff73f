"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray) for every node that can refuse to act.

One :class:`Diagnostics` per node: ``publish(level, message, values)`` sends one
``DiagnosticStatus`` named ``<node>: <what>`` with ``values`` as key/value strings (nested dicts
flattened to ``a.b`` keys, None as ''), stamped with the node clock (sim time when the node runs
on it). With ``update`` given, a timer on the steady clock (so it keeps running when a replayed or
simulated ``/clock`` stops) publishes ``update()`` every ``period_s`` (1 s: a modest rate, what
``diagnostic_aggregator`` and ``rqt_robot_monitor`` expect). The serial bridge, fusion, plant,
imu_filter and tuner nodes use it; ``level`` is one of :data:`OK`, :data:`WARN`, :data:`ERROR`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

OK = 'ok'
WARN = 'warn'
ERROR = 'error'
LEVELS = (OK, WARN, ERROR)
#: Default period of the timer, s.
PERIOD_S = 1.0

Update = Callable[[], tuple[str, str, Mapping[str, Any]]]


def flatten(values: Mapping[str, Any], prefix: str = '') -> dict[str, str]:
    """``{'a': {'b': 1}, 'c': None}`` -> ``{'a.b': '1', 'c': ''}`` (lists as JSON)."""
    out: dict[str, str] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, f'{name}.'))
        elif value is None:
            out[name] = ''
        elif isinstance(value, bool):
            out[name] = str(value).lower()
        elif isinstance(value, float):
            out[name] = repr(value) if math.isfinite(value) else str(value).lower()
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(list(value))
        else:
            out[name] = str(value)
    return out


class Diagnostics:
    """Publisher of one node's diagnostic status (see module docstring)."""

    def __init__(self, node: Any, what: str, *, hardware_id: str = '',
                 update: Update | None = None, period_s: float = PERIOD_S) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.name = f'{node.get_name()}: {what}'
        self.hardware_id = hardware_id
        self.update = update
        self.published = 0
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._timer = None
        if update is not None:
            self._timer = node.create_timer(float(period_s), self.publish_update,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def status(self, level: str, message: str, values: Mapping[str, Any]) -> Any:
        """A ``DiagnosticStatus`` (``level`` one of :data:`LEVELS`)."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        codes = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN,
                 ERROR: DiagnosticStatus.ERROR}
        if level not in codes:
            msg = f'diagnostic level must be one of {LEVELS}, got {level!r}'
            raise ValueError(msg)
        status = DiagnosticStatus()
        status.name = self.name
        status.hardware_id = self.hardware_id
        status.level = codes[level]
        status.message = message
        status.values = [KeyValue(key=k, value=v) for k, v in flatten(values).items()]
        return status

    def publish(self, level: str, message: str, values: Mapping[str, Any]) -> Any:
        """Publish one status now; returns the DiagnosticArray."""
        from diagnostic_msgs.msg import DiagnosticArray

        array = DiagnosticArray()
        array.header.stamp = self.node.get_clock().now().to_msg()
        array.status = [self.status(level, message, values)]
        self._pub.publish(array)
        self.published += 1
        return array

    def publish_update(self) -> None:
        """Publish ``update()`` (the timer callback)."""
        if self.update is not None:
            self.publish(*self.update())


def status_values(status: Any) -> dict[str, str]:
    """A received ``DiagnosticStatus``'s key/values as a dict (tests, the HIL runner)."""
    return {kv.key: kv.value for kv in status.values}
