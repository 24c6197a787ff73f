"""A small node exercising what every balancebot node process needs from its executor.

Run as ``python spin_probe_node.py`` (``run_node``; executor from ``$BALANCEBOT_EXECUTOR``):
timers on a STEADY_TIME and on the node (ROS time) clock count into ``spin_probe/ticks``
(std_msgs/String JSON), ``spin_probe/in`` (std_msgs/Float64) is answered on ``spin_probe/out``
times the parameter ``gain`` (a parameter callback rejects negative values), ``~/which``
(std_srvs/Trigger) answers with the executor's class name. On exit it prints ``clean exit``.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from balancebot_node_helpers.node_main import run_node


def make_probe_node() -> Any:
    """The probe node (rclpy imported here: the test module imports this file without ROS)."""
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from std_msgs.msg import Float64, String
    from std_srvs.srv import Trigger

    class SpinProbeNode(Node):
        def __init__(self) -> None:
            super().__init__('spin_probe')
            self.declare_parameter('gain', 1.0)
            self.add_on_set_parameters_callback(self._on_set)
            self.ticks = {'steady': 0, 'ros': 0}
            self._ticks_pub = self.create_publisher(String, 'spin_probe/ticks', 10)
            self._out = self.create_publisher(Float64, 'spin_probe/out', 10)
            self.create_subscription(Float64, 'spin_probe/in', self._on_in, 10)
            self.create_service(Trigger, '~/which', self._on_which)
            self.create_timer(0.02, lambda: self._tick('steady'),
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.create_timer(0.02, lambda: self._tick('ros'))

        def _tick(self, which: str) -> None:
            self.ticks[which] += 1
            self._ticks_pub.publish(String(data=json.dumps(self.ticks)))

        def _on_set(self, params: list[Any]) -> Any:
            for p in params:
                if p.name == 'gain' and float(p.value) < 0.0:
                    return SetParametersResult(successful=False,
                                               reason=f'gain must be >= 0, got {p.value!r}')
            return SetParametersResult(successful=True)

        def _on_in(self, msg: Any) -> None:
            gain = float(self.get_parameter('gain').value)
            self._out.publish(Float64(data=msg.data * gain))

        def _on_which(self, request: Any, response: Any) -> Any:
            del request
            response.success = True
            response.message = type(self.executor).__name__
            return response

    return SpinProbeNode()


def main() -> None:
    """``run_node`` on the probe; ``clean exit`` once the node is destroyed and rclpy shut down."""
    def before_destroy(node: Any) -> None:
        print(f'before_destroy {node.get_name()}', flush=True)

    run_node(make_probe_node, sys.argv, before_destroy=before_destroy)
    print('clean exit', flush=True)


if __name__ == '__main__':
    main()
