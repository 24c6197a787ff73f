"""Parameter conventions shared by every balancebot node: integers accepted for doubles.

``ros2 param set /tilt_dflc eta_w 0`` sends an INTEGER; rclpy refuses it for a parameter declared
as a double ("Wrong parameter type"), and a params file with ``eta_w: 0`` makes the node fail at
start-up. :class:`NumericParametersMixin` (listed before ``rclpy.node.Node`` in a node's bases)
converts, for every parameter declared with a double (array) default:

* at declaration, an integer (array) override from ``--params-file`` / ``-p`` /
  ``parameter_overrides`` to the double (array);
* on every later set (services, ``set_parameters``), an integer (array) value to the double
  (array), in a pre-set callback that runs before rclpy's type and range checks and before the
  node's own on-set validation, so ranges and validation apply to the converted value.

Nothing else changes type: a string or bool for a double is still refused by rclpy.
"""

from __future__ import annotations

from typing import Any


def coerce_numeric(value: Any, declared_type: int) -> Any:
    """``value`` as the declared double (array) type when it is an integer (array), else as is.

    ``declared_type`` is a ``rcl_interfaces/ParameterType`` constant. Bools are not integers here
    (ROS keeps them apart).
    """
    from rcl_interfaces.msg import ParameterType

    if declared_type == ParameterType.PARAMETER_DOUBLE:
        if isinstance(value, int) and not isinstance(value, bool):
            return float(value)
    elif declared_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        items = list(value) if isinstance(value, (list, tuple)) else None
        if items and all(isinstance(v, int) and not isinstance(v, bool) for v in items):
            return [float(v) for v in items]
    return value


def _default_type(value: Any) -> int | None:
    from rclpy.parameter import Parameter

    try:
        return Parameter.Type.from_parameter_value(value).value
    except TypeError:
        return None


class NumericParametersMixin:
    """Node mixin: integers accepted for double parameters (see module docstring)."""

    def declare_parameters(self, namespace: str, parameters: Any,
                           ignore_override: bool = False) -> Any:
        """``Node.declare_parameters`` with integer overrides of double parameters converted."""
        from rclpy.parameter import Parameter

        if not getattr(self, '_numeric_coercion', False):
            self._numeric_coercion = True
            self.add_pre_set_parameters_callback(self._coerce_numeric_parameters)  # type: ignore[attr-defined]
        overrides = getattr(self, '_parameter_overrides', None)
        if overrides and not ignore_override:
            for entry in parameters:
                if len(entry) < 2:
                    continue
                name = f'{namespace}.{entry[0]}' if namespace else entry[0]
                override = overrides.get(name)
                declared = _default_type(entry[1])
                if override is None or declared is None:
                    continue
                value = coerce_numeric(override.value, declared)
                if value is not override.value:
                    overrides[name] = Parameter(name, value=value)
        return super().declare_parameters(namespace, parameters, ignore_override)  # type: ignore[misc]

    def _coerce_numeric_parameters(self, parameters: list[Any]) -> list[Any]:
        from rclpy.parameter import Parameter

        out = []
        for param in parameters:
            converted = param
            if self.has_parameter(param.name):  # type: ignore[attr-defined]
                declared = self.describe_parameter(param.name).type  # type: ignore[attr-defined]
                value = coerce_numeric(param.value, declared)
                if value is not param.value:
                    converted = Parameter(param.name, value=value)
            out.append(converted)
        return out
