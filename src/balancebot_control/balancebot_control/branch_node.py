"""ROS 2 fuzzy branch node: one class, two instances (``tilt_dflc`` and ``wheel_dflc``).

``branch`` = tilt: ``imu/data`` -> ``u_theta``; ``branch`` = wheel: ``imu/data`` + ``joint_states``
(tilt-corrected wheel odometry, :class:`balancebot_control.estimation.WheelOdometry`) -> ``u_x``.
Outputs are geometry_msgs/WrenchStamped (torque.y, N*m) stamped with the sample they answer.

Driving (issue #13, :mod:`balancebot_control.drive_ros`): the nodes that use the wheel odometry
(the wheel branch, and the tilt branch's lean loop) follow ``drive/reference`` of the ``drive``
node by stamp: x_ref and v_ref replace the scenario's x_ref (the ``reference`` parameter of the
wheel branch then has no effect), the lean loop sees ``x_dot - v_ref``, and the wheel branch
:func:`balancebot_control.learning.wheel_branch_inputs` with ``x_drive = x_ref - x_ref_m`` (as the
core controller). A stale reference (``drive_timeout_s``, 0.5 s) holds the last x_ref with v_ref
0; without any ``drive/reference`` the nodes behave exactly as before.

The node builds the registry's two-branch controller (:func:`balancebot_control.registry.
make_controller`, ``learner`` = dflc | dflc-literal | t1fnn | fcmac, optional ``eta_file``) for the
scenario and seed, resets it with the episode runner's controller generator and runs only its own
branch (:class:`balancebot_control.learning.FuzzyBranch`): both nodes then start from exactly the
parameters the core controller would have (eq 10 jitter included). Learning rates and gains are
live parameters validated by the core's setters; ``~/reset`` restores the initial parameters.
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from balancebot_control.drive_ros import DriveInputsMixin
from balancebot_control.estimation import WheelOdometry
from balancebot_control.learning import ETA_BOUNDS, LEARNERS, wheel_branch_inputs
from balancebot_control.registry import make_controller
from balancebot_control.ros_conversions import (
    PairedInputs,
    SampleInputsMixin,
    command_qos,
    controller_rng_for,
    descriptor,
    float_descriptor,
    int_descriptor,
    load_node_scenario,
    make_wrench,
    run_node,
)

BRANCHES = ('tilt', 'wheel')
OUTPUT_TOPIC = {'tilt': 'u_theta', 'wheel': 'u_x'}
ETA_NAMES = ('eta_w', 'eta_c', 'eta_sigma')
GAIN_NAMES = ('output_gain', 'u_max', 'error_rate_weight')


class BranchNode(NumericParametersMixin, SampleInputsMixin, DriveInputsMixin, Node):
    """One DFLC branch (or T1FNN/FCMAC) behind ROS topics (see module docstring)."""

    def __init__(self, node_name: str | None = None, *, branch: str | None = None,
                 **kwargs: Any) -> None:
        name = node_name or f'{branch or "tilt"}_dflc'
        super().__init__(name, **kwargs)
        self.declare_parameter('branch', branch or 'tilt', descriptor(
            'Which branch: tilt (theta, theta_dot -> u_theta) or wheel (x, x_dot -> u_x).',
            read_only=True))
        self.declare_parameter('learner', 'dflc', descriptor(
            'Fuzzy structure: dflc | dflc-literal (SDFS) | t1fnn | fcmac.', read_only=True))
        self.declare_parameter('eta_file', '', descriptor(
            "ROS-parameter YAML of tuned learning rates (e.g. MJaya's tuned_eta.yaml); empty "
            "keeps the learner's defaults.", read_only=True))
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or file giving the model constants (ranges, limits, LQR prior).',
            read_only=True))
        self.declare_parameter('seed', -1, int_descriptor(
            'Episode seed of the initial-weight jitter (eq 10), applied at start and by '
            '~/reset; -1 keeps the scenario seed.', -1, 2**31 - 1))
        self.declare_parameter('reference', math.nan, descriptor(
            'Set point of the branch (theta_ref rad or x_ref m); NaN uses the scenario value.'))
        self.branch_name = str(self.get_parameter('branch').value)
        learner = str(self.get_parameter('learner').value)
        if self.branch_name not in BRANCHES:
            msg = f'branch parameter must be one of {BRANCHES}, got {self.branch_name!r}'
            raise ValueError(msg)
        if learner not in LEARNERS:
            msg = f'learner parameter must be one of {LEARNERS}, got {learner!r}'
            raise ValueError(msg)
        self._scenario = load_node_scenario(str(self.get_parameter('scenario').value), -1)
        options: dict[str, Any] = {}
        eta_file = str(self.get_parameter('eta_file').value)
        if eta_file:
            options['eta_file'] = eta_file
        self.controller = make_controller(learner, self._scenario, **options)
        self.core = getattr(self.controller, self.branch_name)
        # Live parameters: defaults are the core's preset values (yaml/CLI override them).
        # Rates the controller holds at 0 (the wheel antecedents under the position loop,
        # docs/dflc.md) are read-only 0: `param get` shows the value in effect.
        self.frozen_eta = tuple(getattr(self.controller, 'frozen_eta', {}).get(self.branch_name,
                                                                                ()))
        for key in ETA_NAMES:
            lo, hi = ETA_BOUNDS[key]
            if key in self.frozen_eta:
                self.declare_parameter(key, 0.0, float_descriptor(
                    f'Learning rate {key}: held at 0 by the position loop (docs/dflc.md).',
                    0.0, hi, read_only=True), ignore_override=True)
                continue
            self.declare_parameter(key, float(self.core.eta[key]), float_descriptor(
                f'Learning rate {key} (Table 1: {lo:g} .. {hi:g}; 0 freezes).', 0.0, hi))
        self.declare_parameter('output_gain', float(self.core.output_gain), float_descriptor(
            'Branch output gain G, N*m per unit fuzzy output.', 1e-6, 1e3))
        self.declare_parameter('u_max', float(self.core.u_max), float_descriptor(
            'Branch saturation |u| <= u_max, N*m.', 1e-6, 1e3))
        self.declare_parameter('error_rate_weight', float(self.core.error_rate_weight),
                               float_descriptor('Composite-error weight lambda of the rate, s.',
                                                0.0, 100.0))
        self.declare_parameter('adapt', True, descriptor('Adapt the fuzzy parameters online.'))
        self.declare_parameter('telemetry_every', 0, int_descriptor(
            'Publish the learning-parameter vector on ~/parameters every N samples (0: never).',
            0, 1_000_000))
        self._steps = 0
        self._apply({p: self.get_parameter(p).value for p in (*ETA_NAMES, *GAIN_NAMES, 'adapt')})
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.reset_branch()

        out = OUTPUT_TOPIC[self.branch_name]
        self._pub = self.create_publisher(WrenchStamped, out, command_qos())
        self._tel_pub = self.create_publisher(Float64MultiArray, '~/parameters', 10)
        self.odometry = None
        # The tilt branch needs x, x_dot too when the controller has a position loop (its
        # theta_ref = controller.lean(x, x_dot, x_ref, theta_ref); docs/dflc.md).
        self.lean = getattr(self.controller, 'lean', None) if self.branch_name == 'tilt' else None
        if self.branch_name == 'wheel' or self.lean is not None:
            self.odometry = WheelOdometry(self._scenario.plant.wheel_radius_m,
                                          self._scenario.initial_state.x_m)
            slots: tuple[str, ...] = ('imu', 'joints')
        else:
            slots = ('imu',)
        # The odometry users follow drive/reference (DriveInputsMixin._compute waits for it).
        compute = self._compute if self.odometry is not None else self._compute_undriven
        self._pairs = PairedInputs(slots, compute, self._pub.publish, self._warn,
                                   on_restart=self._on_restart)
        if self.odometry is not None:
            self.init_drive()
        self._imu_sub = self.create_subscription(Imu, 'imu/data', self._on_imu,
                                                 qos_profile_sensor_data)
        if self.odometry is not None:
            self._joint_sub = self.create_subscription(JointState, 'joint_states',
                                                       self._on_joints, qos_profile_sensor_data)
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)

    # -- parameters -----------------------------------------------------------------------------

    def _apply(self, values: dict[str, Any]) -> None:
        """Hand parameter values to the core (its setters raise on invalid values)."""
        core = self.core
        if any(k in values for k in ETA_NAMES):
            eta = {k: float(values.get(k, core.eta[k])) for k in ETA_NAMES}
            # Rates the controller holds at 0 stay 0 (the graph keeps matching the core runner).
            for k in self.frozen_eta:
                eta[k] = 0.0
            core.set_learning_rates(eta['eta_w'], eta['eta_c'], eta['eta_sigma'])
        if 'output_gain' in values:
            core.set_output_gain(float(values['output_gain']))
        if 'u_max' in values:
            core.set_saturation(float(values['u_max']))
        if 'error_rate_weight' in values:
            core.set_error_rate_weight(float(values['error_rate_weight']))
        if 'adapt' in values:
            core.adapt = bool(values['adapt'])
        if 'reference' in values:
            ref = float(values['reference'])
            if math.isinf(ref):
                msg = f'reference must be finite or NaN, got {ref!r}'
                raise ValueError(msg)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        old_eta = dict(self.core.eta)
        old = (self.core.output_gain, self.core.u_max, self.core.error_rate_weight,
               self.core.adapt)
        try:
            self._apply(values)
        except (TypeError, ValueError) as exc:
            # Restore the old values: a rejected change must leave everything as it was.
            self.core.set_learning_rates(old_eta['eta_w'], old_eta['eta_c'], old_eta['eta_sigma'])
            self.core.set_output_gain(old[0])
            self.core.set_saturation(old[1])
            self.core.set_error_rate_weight(old[2])
            self.core.adapt = old[3]
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def reference(self) -> float:
        """Branch set point (rad for tilt, m for wheel)."""
        ref = float(self.get_parameter('reference').value)
        if not math.isnan(ref):
            return ref
        if self.branch_name == 'tilt':
            return math.radians(float(self._scenario.theta_ref_deg))
        return float(self._scenario.x_ref_m)

    # -- episode --------------------------------------------------------------------------------

    def reset_branch(self) -> None:
        """Initial fuzzy parameters, exactly as the core controller's reset draws them."""
        self.controller.reset(controller_rng_for(self.episode_seed()))
        self._apply({p: self.get_parameter(p).value for p in (*ETA_NAMES, *GAIN_NAMES, 'adapt')})

    def _on_restart(self) -> None:
        if self.odometry is not None:
            self.odometry.reset()
            self.drive_restart()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        self.reset_branch()
        self._pairs.reset()
        self._on_restart()
        if self.odometry is not None:
            self._drive.reset()
        response.success = True
        response.message = f'{self.branch_name} branch: initial fuzzy parameters restored'
        return response

    # -- data -----------------------------------------------------------------------------------

    def _compute_undriven(self, key: int, parts: dict[str, Any]) -> WrenchStamped:
        return self._compute_sample(key, parts, None)

    def _compute_sample(self, key: int, parts: dict[str, Any],
                        drive: tuple[float, float] | None) -> WrenchStamped:
        """The branch torque for one sample; ``drive`` = (x_ref, v_ref) or None (module doc)."""
        theta, theta_dot = parts['imu']
        reference = self.reference()
        if self.odometry is None:
            inputs = (theta, theta_dot)
        else:
            angles, rates = parts['joints']
            x, x_dot = self.odometry.update(angles, rates, theta, theta_dot)
            x0 = float(self._scenario.x_ref_m)
            if self.lean is None and drive is None:
                inputs = (x, x_dot)
            elif self.lean is None:
                x_w, v_w, reference = wheel_branch_inputs(x, x_dot, drive[0], drive[1],
                                                          drive[0] - x0)
                inputs = (x_w, v_w)
            else:
                inputs = (theta, theta_dot)
                x_ref, v_ref = (x0, 0.0) if drive is None else drive
                reference = self.lean(x, x_dot - v_ref, x_ref, reference)
        u = float(self.core.step(inputs, reference))
        self._steps += 1
        every = int(self.get_parameter('telemetry_every').value)
        if every and self._steps % every == 0:
            self.publish_parameters()
        if not math.isfinite(u):
            msg = f'{self.branch_name} branch returned a non-finite torque {u!r}'
            raise ValueError(msg)
        return make_wrench(key, u)

    def publish_parameters(self) -> None:
        """Publish the learning-parameter vector on ``~/parameters`` (order: get_parameters())."""
        values = self.core.get_parameters()
        msg = Float64MultiArray(data=[float(v) for v in values.values()])
        msg.layout.dim = [MultiArrayDimension(label=','.join(values), size=len(values),
                                              stride=len(values))]
        self._tel_pub.publish(msg)


def main_tilt(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control tilt_dflc`` (branch = tilt)."""
    run_node(lambda: BranchNode('tilt_dflc', branch='tilt'), args)


def main_wheel(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control wheel_dflc`` (branch = wheel)."""
    run_node(lambda: BranchNode('wheel_dflc', branch='wheel'), args)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control branch`` (``branch`` from the parameters)."""
    run_node(BranchNode, args)


if __name__ == '__main__':
    main()
