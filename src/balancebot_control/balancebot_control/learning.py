"""Fuzzy branch core, two-branch fuzzy controller and the registry factories of the fuzzy family.

One :class:`FuzzyBranch` class serves the Tilt branch (inputs ``(theta, theta_dot)``, tracks
``theta_ref``) and the Wheel branch (inputs ``(x, x_dot)``, tracks ``x_ref``) of the paper's
DFLC (Sections 3.1-3.6), and the T1FNN/FCMAC baselines through the same interface (``learner``
switch). :class:`FuzzyController` = two branches + a
:class:`~balancebot_control.fusion.TorqueFusion`.

Per step (Section 3.6): normalize (eq 5) -> fuzzy output ``y`` (eqs 6-9) -> branch torque
``u = sat(G y, +-u_max)`` -> error ``e`` -> gradient step (11)-(14) -> projection (eq 21).

Sign convention (docs/dflc.md). The branch error is ``e = (y_ref - y1) + lambda (0 - y2)`` with
``y1`` the branch's first input (theta or x, SI units) and ``y2`` its rate; ``lambda = 0`` is the
paper's ``e = y_ref - y``. With ``E = e^2 / 2`` and a constant assumed plant sensitivity
``s = dy1/du`` (``output_sensitivity``), ``dE/du = -s e`` and every parameter ``phi`` follows
``phi <- Pi_Omega[phi - eta_phi (-s e) G dy/dphi]``. The paper's laws (11)-(14) are exactly this
with ``s = -1/2`` and ``G = 1``; ``s < 0`` is also the physically right sign here: a positive
torque (robot driven forward) pitches the body backwards (reaction ``-u``), and in the balanced
closed loop the non-minimum-phase wheel response also moves ``x`` backwards first.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from balancebot_control.fcmac import FCMAC
from balancebot_control.fusion import TorqueFusion
from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.normalization import (
    PAPER_TILT_RANGES,
    PAPER_WHEEL_RANGES,
    TILT_RANGES,
    WHEEL_RANGES,
    Normalizer,
)
from balancebot_control.sdfs import SDFS, Learner
from balancebot_control.t1fnn import T1FNN

#: Table 1 learning-rate bounds (eta_w, eta_c, eta_sigma).
ETA_BOUNDS: dict[str, tuple[float, float]] = {
    'eta_w': (1e-4, 1e-2),
    'eta_c': (1e-4, 5e-3),
    'eta_sigma': (1e-5, 1e-3),
}
LEARNERS = ('dflc', 'dflc-literal', 't1fnn', 'fcmac')
BRANCHES = ('tilt', 'wheel')
#: Shipped learning-rate files, installed as package data beside this module (plain and
#: symlink installs alike; setup.py package_data).
DATA_DIR = Path(__file__).resolve().parent / 'data'
DEFAULT_ETA_FILE = DATA_DIR / 'default_eta.yaml'
TUNED_ETA_FILE = DATA_DIR / 'tuned_eta.yaml'
ALPHA = 0.7
#: Lower bound on the spreads of the fitted prior (normalized units; docs/dflc.md).
PRIOR_SIGMA_FLOOR = 0.15
W_INIT_EPSILON = 1e-3
#: Composite-error weights lambda (s) of the working variant, tilt and wheel: 0 = the paper's
#: ``e = y_ref - y``. Tilt 0.3 s: the adaptation then drives the sliding variable
#: ``theta_ref - theta - 0.3 theta_dot`` to zero, not the tilt alone (with lambda = 0 the large
#: tilt error of a 30 deg start reshapes the surface within 0.2 s and the robot falls;
#: docs/paper-deviations.md).
DFLC_ERROR_RATE_WEIGHT = {'tilt': 0.3, 'wheel': 0.0}
#: LQR weights of the prior of the working variants (x, x_dot, theta, theta_dot) and R,
#: independent of the ``lqr`` baseline's defaults so that re-tuning that baseline does not move
#: the fuzzy controllers. Chosen (docs/dflc.md "Robust prior") among the weightings whose LQR
#: keeps every closed-loop pole of the linearized ZOH plant inside |z| < 1 with the fast pole
#: at z >= -0.5 on the corners of body mass x0.65-1.35 and CoM distance x0.7-1.3 (the previous
#: diag(3, 30, 1000, 3), R = 1 put it at z = -1.31, unstable, on the light and short corner),
#: by falls, then tilt RMSE, on training seeds 0-1 of case1/case2 and family seed 7.
PRIOR_Q: tuple[float, float, float, float] = (1.0, 100.0, 1000.0, 0.01)
PRIOR_R = 10.0
#: Position loop through the tilt reference (eq 18's time-varying ``theta_ref,k``; docs/dflc.md
#: "Position loop"): ``theta_ref = theta_ref0 - clip(k_x (x - x_ref) + k_v x_dot, +-max)``
#: (``x_dot - x_dot_ref`` for ``x_dot`` when driven).
LEAN_K_X = 0.12                    # rad per m of position error
LEAN_K_V = 0.23                    # rad per m/s of wheel speed
LEAN_MAX_RAD = math.radians(1.5)   # bound of the lean, rad
#: Default of the ``position_loop`` option of ``dflc``/``t1fnn``/``fcmac`` (lean reference +
#: wheel antecedents fixed at the prior). The ROS tilt node also subscribes to joint_states for
#: x, x_dot when it is on, so the graph still reproduces the core runner bit for bit.
DFLC_POSITION_LOOP = True


class LearningError(ControllerError):
    """A fuzzy branch/controller option or parameter is invalid (subclass of ControllerError)."""


def _finite(name: str, value: Any, *, positive: bool = False, non_negative: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        msg = f'{name} must be a number, got {value!r}'
        raise LearningError(msg) from None
    if not math.isfinite(v) or (positive and v <= 0.0) or (non_negative and v < 0.0):
        cond = ' and > 0' if positive else ' and >= 0' if non_negative else ''
        msg = f'{name} must be finite{cond}, got {value!r}'
        raise LearningError(msg)
    return v


def make_learner(learner: str, n_inputs: int, n_sets: int, *, w_max: float, sigma_min: float,
                 sigma_max: float) -> Learner:
    """Structure behind a learner name: SDFS for dflc/dflc-literal, T1FNN, FCMAC."""
    if learner in ('dflc', 'dflc-literal'):
        return SDFS(n_inputs, n_sets, w_max=w_max, sigma_min=sigma_min, sigma_max=sigma_max)
    if learner == 't1fnn':
        return T1FNN(n_inputs, n_sets, w_max=w_max, sigma_min=sigma_min, sigma_max=sigma_max)
    if learner == 'fcmac':
        return FCMAC(n_inputs, n_sets, 2, w_max=w_max, sigma_min=sigma_min, sigma_max=sigma_max)
    msg = f'unknown learner {learner!r}; choose one of {", ".join(LEARNERS)}'
    raise LearningError(msg)


class FuzzyBranch:
    """One DFLC branch (or a baseline behind the same interface), ROS-free.

    Parameters
    ----------
    name : label used in telemetry keys (``'tilt'``/``'wheel'``).
    ranges : ``n`` input ranges ``(min, max)`` in SI units (eq 5).
    learner : ``dflc``, ``dflc-literal`` (both SDFS), ``t1fnn`` or ``fcmac``.
    n_sets : ``N_s`` sets per input (Table 1: 3).
    eta_w, eta_c, eta_sigma : learning rates (Table 1 bounds unless ``strict_eta=False``;
        0 freezes a group).
    output_gain : ``G``, N*m per unit fuzzy output.
    u_max : branch saturation, N*m.
    w_max, sigma_min, sigma_max : projection bounds (eq 21), ``w`` in fuzzy-output units.
    w_init_epsilon : eq 10 ``w(0) ~ U(+-epsilon)`` (added to the prior when one is given).
    error_rate_weight : ``lambda`` of the composite error, s (0 = paper).
    output_sensitivity : assumed ``dy1/du`` of the gradient (paper: -1/2); see module docstring.
    prior : optional initial parameters ``{name: array}`` (e.g. from :func:`fit_lqr_prior`).
    seed : seed of the generator used by :meth:`reset` when no ``rng`` is passed.

    """

    def __init__(self, name: str, ranges: Sequence[Sequence[float]], learner: str = 'dflc', *,
                 n_sets: int = 3, eta_w: float = 1e-3, eta_c: float = 1e-4,
                 eta_sigma: float = 1e-5, output_gain: float = 1.0, u_max: float = 2.0,
                 w_max: float = 10.0, sigma_min: float = 0.05, sigma_max: float = 1.0,
                 w_init_epsilon: float = W_INIT_EPSILON, error_rate_weight: float = 0.0,
                 output_sensitivity: float = -0.5,
                 prior: Mapping[str, ArrayLike] | None = None, seed: int = 0,
                 strict_eta: bool = True) -> None:
        self.name = str(name)
        self.learner_name = learner
        self.normalizer = Normalizer(ranges)
        self._offset = self.normalizer.offset
        self._scale = self.normalizer.scale
        self.learner = make_learner(learner, self.normalizer.n_inputs, n_sets,
                                    w_max=_finite('w_max', w_max, positive=True),
                                    sigma_min=_finite('sigma_min', sigma_min, positive=True),
                                    sigma_max=_finite('sigma_max', sigma_max, positive=True))
        self.strict_eta = bool(strict_eta)
        self.eta: dict[str, float] = {}
        self.set_learning_rates(eta_w, eta_c, eta_sigma)
        self.set_output_gain(output_gain)
        self.set_saturation(u_max)
        self.set_error_rate_weight(error_rate_weight)
        self.output_sensitivity = _finite('output_sensitivity', output_sensitivity)
        if self.output_sensitivity == 0.0:
            msg = 'output_sensitivity must be non-zero (it sets the gradient sign), got 0'
            raise LearningError(msg)
        self.w_init_epsilon = _finite('w_init_epsilon', w_init_epsilon, non_negative=True)
        self.seed = int(seed)
        self.adapt = True
        self._initial = self.learner.copy_params()
        if prior is not None:
            self.set_prior(prior)
        self.last_error = 0.0
        self.last_output = 0.0
        self.last_inputs: tuple[float, ...] = (0.0,) * self.normalizer.n_inputs
        self.reset()

    # -- configuration -----------------------------------------------------------------------
    def set_learning_rates(self, eta_w: float, eta_c: float, eta_sigma: float) -> None:
        """Set ``(eta_w, eta_c, eta_sigma)``; with ``strict_eta`` each must be 0 or in Table 1."""
        values = {'eta_w': eta_w, 'eta_c': eta_c, 'eta_sigma': eta_sigma}
        checked = {}
        for key, value in values.items():
            v = _finite(key, value, non_negative=True)
            lo, hi = ETA_BOUNDS[key]
            if self.strict_eta and v != 0.0 and not lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9):
                msg = f'{key}={value!r} outside the Table 1 bounds [{lo:g}, {hi:g}] (or 0)'
                raise LearningError(msg)
            checked[key] = v
        self.eta = checked
        self._eta_group = {'w': checked['eta_w'], 'c': checked['eta_c'],
                           'sigma': checked['eta_sigma']}
        self._eta_flat = self.learner.eta_vector(self._eta_group)
        self._rates = (checked['eta_w'], checked['eta_c'], checked['eta_sigma'])

    def set_output_gain(self, output_gain: float) -> None:
        """Output scaling ``G`` (N*m per fuzzy-output unit, > 0)."""
        self.output_gain = _finite('output_gain', output_gain, positive=True)

    def set_saturation(self, u_max: float) -> None:
        """Branch saturation ``|u| <= u_max``, N*m (> 0)."""
        self.u_max = _finite('u_max', u_max, positive=True)

    def set_error_rate_weight(self, error_rate_weight: float) -> None:
        """Composite-error weight ``lambda`` >= 0, s."""
        self.error_rate_weight = _finite('error_rate_weight', error_rate_weight,
                                         non_negative=True)

    def set_prior(self, prior: Mapping[str, ArrayLike]) -> None:
        """Use ``prior`` as the initial parameters restored by :meth:`reset`."""
        try:
            self.learner.load_params({k: np.asarray(v, dtype=float) for k, v in prior.items()})
        except ValueError as exc:
            msg = f'branch {self.name}: invalid prior: {exc}'
            raise LearningError(msg) from None
        self.learner.project()
        self._initial = self.learner.copy_params()

    # -- run time ----------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restore the initial parameters; ``w(0) += U(+-epsilon)`` drawn from ``rng`` (eq 10)."""
        gen = rng if rng is not None else np.random.default_rng(self.seed)
        self.learner.load_params(self._initial)
        if self.w_init_epsilon > 0.0:
            w = self.learner.params['w']
            w += gen.uniform(-self.w_init_epsilon, self.w_init_epsilon, w.shape)
        self.learner.project()
        self.last_error = 0.0
        self.last_output = 0.0

    def error(self, inputs: Sequence[float], reference: float) -> float:
        """Branch tracking error ``e = (ref - y1) - lambda y2`` (SI units of ``y1``)."""
        e = reference - inputs[0]
        if self.error_rate_weight and len(inputs) > 1:
            e -= self.error_rate_weight * inputs[1]
        return e

    def output(self, inputs: ArrayLike) -> float:
        """Saturated branch torque for raw ``inputs`` without adaptation, N*m."""
        z = self.normalizer.normalize(inputs)
        u = self.output_gain * self.learner.output(z)
        return min(max(u, -self.u_max), self.u_max)

    def step(self, inputs: ArrayLike, reference: float = 0.0) -> float:
        """One control period: torque component (N*m) from raw ``inputs``, then adapt (11)-(14).

        The adaptation uses the error of the current sample and the gradients at the current
        parameters (Section 3.6 Steps 2-4); it passes straight through the branch saturation.
        """
        values = [float(v) for v in inputs]
        if len(values) == 2 and self.normalizer.n_inputs == 2:
            return self.step2(values[0], values[1], float(reference))
        z = self.normalizer.normalize_floats(values)
        e = self.error(values, float(reference))
        gain = self.output_gain
        if self.adapt:
            scale = self.output_sensitivity * e * gain      # = -dE/du * G
            rate_w, rate_c, rate_sigma = self._rates
            y = self.learner.step_floats(z, rate_w * scale, rate_c * scale, rate_sigma * scale)
        else:
            y = self.learner.output_floats(z)
        return self._finish(gain * y, e, tuple(values))

    def step2(self, y1: float, y2: float, reference: float) -> float:
        """:meth:`step` of a two-input branch from floats (the controllers' hot path, same result).

        ``y1``, ``y2``: the raw inputs (theta, theta_dot or x, x_dot; SI units).
        """
        if math.isnan(y1) or math.isnan(y2):                # the normalizer's error
            self.normalizer.normalize_floats([y1, y2])
        lo0, lo1 = self._offset
        k0, k1 = self._scale
        z0 = (y1 - lo0) * k0
        z0 = 0.0 if z0 < 0.0 else 1.0 if z0 > 1.0 else z0   # eq 5
        z1 = (y2 - lo1) * k1
        z1 = 0.0 if z1 < 0.0 else 1.0 if z1 > 1.0 else z1
        e = reference - y1
        lam = self.error_rate_weight
        if lam:
            e -= lam * y2
        gain = self.output_gain
        if self.adapt:
            scale = self.output_sensitivity * e * gain      # = -dE/du * G
            rate_w, rate_c, rate_sigma = self._rates
            y = self.learner.step2(z0, z1, rate_w * scale, rate_c * scale, rate_sigma * scale)
        else:
            y = self.learner.output_floats([z0, z1])
        u = gain * y                                        # _finish, inlined
        lim = self.u_max
        u = lim if u > lim else -lim if u < -lim else u
        self.last_error = e
        self.last_output = u
        self.last_inputs = (y1, y2)
        return u

    def _finish(self, u: float, e: float, values: tuple[float, ...]) -> float:
        """Branch saturation; keeps ``e``, ``u`` and the inputs for telemetry."""
        lim = self.u_max
        u = lim if u > lim else -lim if u < -lim else u
        self.last_error = e
        self.last_output = u
        self.last_inputs = values
        return u

    def parameter_update(self, inputs: ArrayLike, reference: float) -> dict[str, NDArray]:
        """The increments ``Delta phi`` one :meth:`step` would apply before projection (tests)."""
        values = np.asarray(inputs, dtype=float).ravel()
        z = self.normalizer.normalize(values)
        _, grads = self.learner.output_and_gradients(z)
        scale = self.output_sensitivity * self.error(values.tolist(), float(reference))
        scale *= self.output_gain
        return {k: self._eta_group[g] * scale * grads[k] for k, g in self.learner.groups.items()}

    def get_parameters(self) -> dict[str, float]:
        """Flat ``{'<branch>.<param><index>': value}`` of all learning parameters + e and u."""
        out: dict[str, float] = {}
        for key, value in self.learner.params.items():
            for idx, v in np.ndenumerate(value):
                out[f'{self.name}.{key}' + '_'.join(str(i) for i in idx)] = float(v)
        out[f'{self.name}.e'] = self.last_error
        out[f'{self.name}.u'] = self.last_output
        return out


def fit_prior(branch: FuzzyBranch, target: Any, n_samples: int = 300,
              seed: int = 12345, sigma_floor: float = PRIOR_SIGMA_FLOOR,
              ) -> dict[str, NDArray[np.float64]]:
    """Least-squares projection of a target torque surface onto the branch's fuzzy basis.

    ``target(values (N, n)) -> (N,)`` torque in N*m. Samples: a third Gaussian around the origin
    with std 5 % of each range, a third with 15 %, a third uniform over the normalization box.
    The saturated branch torque ``sat(G y)`` is fitted, so consequents may lie beyond ``u_max``
    (a linear region that then saturates, like the LQR's). All learner parameters are fitted
    within the projection bounds, spreads additionally >= ``sigma_floor`` (a smooth
    surface: steep, narrow sets amplify sensor noise and make the centre gradient (12), which
    scales with 1/sigma^2, large); trust-region reflective least squares with the analytic
    Jacobian. Returns the fitted parameter dict. Deterministic for a given ``seed``.
    """
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    lo = np.array([r[0] for r in branch.normalizer.ranges])
    hi = np.array([r[1] for r in branch.normalizer.ranges])
    third = n_samples // 3
    near = rng.normal(0.0, 0.05 * (hi - lo), (third, lo.size))
    mid = rng.normal(0.0, 0.15 * (hi - lo), (third, lo.size))
    unif = rng.uniform(lo, hi, (n_samples - 2 * third, lo.size))
    values = np.clip(np.vstack([near, mid, unif]), lo, hi)
    goal = np.clip(np.asarray(target(values), dtype=float), -branch.u_max, branch.u_max)
    zs = [branch.normalizer.normalize(v) for v in values]
    learner = branch.learner
    gain = branch.output_gain
    saved = learner.copy_params()

    def residual_and_jac(vec):
        learner.set_vector(vec)
        res = np.empty(len(zs))
        jac = np.empty((len(zs), vec.size))
        for j, z in enumerate(zs):
            y, g = learner.output_and_gradients(z)
            u = gain * y
            if abs(u) > branch.u_max:        # the branch saturation: flat, no gradient
                res[j] = math.copysign(branch.u_max, u) - goal[j]
                jac[j] = 0.0
            else:
                res[j] = u - goal[j]
                jac[j] = gain * np.concatenate([g[k].ravel() for k in learner.groups])
        return res, jac

    cache: dict[str, Any] = {}

    def fun(vec):
        cache['r'], cache['j'] = residual_and_jac(vec)
        cache['v'] = vec.copy()
        return cache['r']

    def jac(vec):
        if 'v' not in cache or not np.array_equal(cache['v'], vec):
            fun(vec)
        return cache['j']

    lower, upper = learner.vector_bounds()
    is_sigma = np.concatenate([np.full(learner.params[k].size, learner.groups[k] == 'sigma')
                               for k in learner.groups])
    lower = np.where(is_sigma, np.maximum(lower, sigma_floor), lower)
    x0 = np.clip(learner.get_vector(), lower, upper)
    sol = least_squares(fun, x0, jac=jac, bounds=(lower, upper), max_nfev=200)
    learner.set_vector(sol.x)
    fitted = learner.copy_params()
    learner.load_params(saved)
    return fitted


@functools.lru_cache(maxsize=64)
def _cached_lqr_prior(learner: str, branch: str, gain_row: tuple[float, ...], *, alpha: float,
                      u_max: float, output_gain: float) -> dict[str, NDArray[np.float64]]:
    fb = FuzzyBranch(branch, branch_ranges(branch, learner), learner=learner, u_max=u_max,
                     output_gain=output_gain, w_init_epsilon=0.0)
    k = np.asarray(gain_row)
    share = alpha if branch == 'tilt' else 1.0 - alpha
    cols = (2, 3) if branch == 'tilt' else (0, 1)

    def target(values):
        return -(values @ k[list(cols)]) / share
    return fit_prior(fb, target)


def fit_lqr_prior(learner: str, branch: str, scenario: Any, *, alpha: float = ALPHA,
                  u_max: float | None = None, output_gain: float = 1.0,
                  q: Sequence[float] = PRIOR_Q, r: float = PRIOR_R,
                  ) -> dict[str, NDArray[np.float64]]:
    """Prior of the working variants: the LQR surface of ``scenario`` projected on the basis.

    The branch's share of ``u = -K s`` (tilt: ``-(K_theta theta + K_theta_dot theta_dot)/alpha``;
    wheel: ``-(K_x x + K_x_dot x_dot)/(1 - alpha)``), saturated at ``u_max``, fitted with
    :func:`fit_prior`. ``K`` is :func:`balancebot_control.lqr.design_lqr` with the weights
    ``q`` (x, x_dot, theta, theta_dot) and ``r`` (default :data:`PRIOR_Q`, :data:`PRIOR_R`).
    """
    from balancebot_control.lqr import design_lqr

    if branch not in BRANCHES:
        msg = f'branch must be one of {BRANCHES}, got {branch!r}'
        raise LearningError(msg)
    k = tuple(float(v) for v in design_lqr(scenario, q, r))
    if u_max is None:
        u_max = _branch_u_max(branch, scenario, alpha)
    prior = _cached_lqr_prior(learner, branch, k, alpha=float(alpha), u_max=float(u_max),
                              output_gain=float(output_gain))
    return {key: v.copy() for key, v in prior.items()}


def _torque_limit(scenario: Any) -> float:
    return float(scenario.actuator.torque_limit_nm) if scenario is not None else 2.0


def _branch_u_max(branch: str, scenario: Any, alpha: float) -> float:
    """Branch saturation of the working variants: the actuator limit over the branch's share.

    Tilt ``limit / alpha``, wheel ``limit / (1 - alpha)``: each share of the fusion (eq 4) can
    then reach the actuator limit, and the fused prior is the LQR law clipped at the limit
    (``alpha u_theta + (1 - alpha) u_x = -K s``) wherever the inputs lie inside the
    normalization box. With the limit on both branches (the paper's Step 3) the wheel share
    stopped at 0.6 N*m, i.e. the speed feedback of the prior saturated at 0.19 m/s (measured
    in docs/paper-deviations.md). ``dflc-literal`` keeps the actuator limit.
    """
    share = alpha if branch == 'tilt' else 1.0 - alpha
    limit = _torque_limit(scenario)
    return limit / share if share > 0.0 else limit


def branch_ranges(branch: str, learner: str) -> tuple[tuple[float, float], ...]:
    """Normalization ranges (eq 5) of a branch: the paper's for ``dflc-literal``, else working."""
    if learner == 'dflc-literal':
        return PAPER_TILT_RANGES if branch == 'tilt' else PAPER_WHEEL_RANGES
    return TILT_RANGES if branch == 'tilt' else WHEEL_RANGES


def branch_options(branch: str, learner: str, scenario: Any = None,
                   alpha: float = ALPHA, *, prior_q: Sequence[float] = PRIOR_Q,
                   prior_r: float = PRIOR_R) -> dict[str, Any]:
    """Documented constructor options of ``FuzzyBranch`` for a branch/learner (docs/dflc.md).

    ``dflc-literal``: paper only (G = 1, ``u_max`` = actuator limit, ``w(0) ~ U(+-1e-3)``,
    ``lambda = 0``, no prior, Table 1 upper-bound learning rates, the paper's ranges).
    ``dflc``, ``t1fnn``, ``fcmac``: LQR prior (weights ``prior_q``, ``prior_r``), branch
    saturation at the limit over the branch's share, the working ranges, the composite error
    (``lambda`` = :data:`DFLC_ERROR_RATE_WEIGHT`), learning rates of data/default_eta.yaml.
    """
    if branch not in BRANCHES:
        msg = f'branch must be one of {BRANCHES}, got {branch!r}'
        raise LearningError(msg)
    if learner not in LEARNERS:
        msg = f'unknown learner {learner!r}; choose one of {", ".join(LEARNERS)}'
        raise LearningError(msg)
    opts: dict[str, Any] = {'name': branch, 'ranges': branch_ranges(branch, learner),
                            'learner': learner}
    if learner == 'dflc-literal':
        opts.update(u_max=_torque_limit(scenario), output_gain=1.0, error_rate_weight=0.0,
                    **literal_eta())
        return opts
    u_max = _branch_u_max(branch, scenario, alpha)
    opts.update(u_max=u_max, error_rate_weight=DFLC_ERROR_RATE_WEIGHT[branch],
                **load_eta(DEFAULT_ETA_FILE, branch))
    if scenario is not None:
        opts['prior'] = fit_lqr_prior(learner, branch, scenario, alpha=alpha, u_max=u_max,
                                      q=prior_q, r=prior_r)
    return opts


def literal_eta() -> dict[str, float]:
    """Table 1 upper bounds: the fastest learning the paper allows (dflc-literal)."""
    return {k: hi for k, (_, hi) in ETA_BOUNDS.items()}


@functools.lru_cache(maxsize=32)
def _parsed_yaml(path: str, mtime_ns: int, size: int) -> Any:
    """YAML of ``path``, cached per file version (path, mtime, size).

    The batched engine builds thousands of controllers; one parse cost ~4 ms.
    """
    del mtime_ns, size   # cache key only
    import yaml

    return yaml.safe_load(Path(path).read_text())


def load_eta(path: Path | str, branch: str) -> dict[str, float]:
    """Read ``{<branch>_dflc: {ros__parameters: {eta_w, eta_c, eta_sigma}}}`` from ``path``."""
    import yaml

    p = Path(path)
    try:
        st = p.stat()
        data = _parsed_yaml(str(p.absolute()), st.st_mtime_ns, st.st_size)
    except (OSError, yaml.YAMLError) as exc:
        msg = f'cannot read learning rates from {p}: {exc}'
        raise LearningError(msg) from None
    key = f'{branch}_dflc'
    try:
        params = data[key]['ros__parameters']
        return {name: float(params[name]) for name in ETA_BOUNDS}
    except (KeyError, TypeError, ValueError):
        msg = f'{p}: expected {key}.ros__parameters with eta_w, eta_c, eta_sigma'
        raise LearningError(msg) from None


class LeanReference:
    """Drift-dependent tilt reference (the position loop of the working variants).

    ``theta_ref = theta_ref0 - clip(k_x (x - x_ref) + k_v x_dot, -max_rad, max_rad)`` (rad):
    a robot ahead of ``x_ref`` or rolling forward is asked to lean back, which is how an
    inverted pendulum on wheels returns. Fed to the tilt branch as its ``theta_ref,k`` (eq 18),
    so the tilt error ``e_theta = theta_ref - theta`` of the adaptation (11)-(14) carries the
    position error and the learned torque offset can no longer hold the robot at any ``x``.

    Parameters
    ----------
    k_x : rad per m of position error (>= 0).
    k_v : rad per m/s of wheel speed (>= 0).
    max_rad : bound of the lean, rad (> 0).

    """

    def __init__(self, k_x: float = LEAN_K_X, k_v: float = LEAN_K_V,
                 max_rad: float = LEAN_MAX_RAD) -> None:
        self.k_x = _finite('lean_k_x', k_x, non_negative=True)
        self.k_v = _finite('lean_k_v', k_v, non_negative=True)
        self.max_rad = _finite('lean_max', max_rad, positive=True)

    def __call__(self, x_m: float, x_dot_mps: float, x_ref_m: float = 0.0,
                 theta_ref_rad: float = 0.0) -> float:
        """Tilt reference, rad, from the wheel position (m) and speed (m/s)."""
        lean = self.k_x * (x_m - x_ref_m) + self.k_v * x_dot_mps
        m = self.max_rad
        lean = -m if -m > lean else lean                    # max(lean, -m), NaN passes
        return theta_ref_rad - (m if m < lean else lean)    # min(., m)


def wheel_branch_inputs(x_m: float, x_dot_mps: float, x_ref_m: float, x_dot_ref_mps: float = 0.0,
                        x_drive_m: float = 0.0) -> tuple[float, float, float]:
    """Wheel-branch inputs and reference ``(x - x_drive, x_dot - x_dot_ref, x_ref - x_drive)``.

    The wheel branch's antecedents (eq 5) normalize the raw ``x`` over +-0.2 m around 0 (the
    paper's ``x_ref = 0``). A driven robot's ``x_ref`` moves metres away, so the displacement the
    driving added (``x_drive``, :class:`~balancebot_control.interfaces.Reference`) is taken off
    both the input and the reference: the branch sees the same tracking error ``x_ref - x`` and
    stays inside its ranges. Without driving (``x_drive = x_dot_ref = 0``) the result is
    ``(x, x_dot, x_ref)`` to the bit (``v - 0.0 == v`` for every float, -0.0 included), so every
    static ``x_ref`` behaves as before. The ROS wheel-branch node should use this function too,
    so the graph and the core runner stay equal.
    """
    return x_m - x_drive_m, x_dot_mps - x_dot_ref_mps, x_ref_m - x_drive_m


class FuzzyController:
    """Tilt branch + Wheel branch + fusion (eq 4): the DFLC and the fuzzy baselines.

    ``compute`` feeds ``(theta, theta_dot)`` with ``theta_ref`` to the tilt branch and
    ``(x, x_dot)`` with ``x_ref`` to the wheel branch, and fuses the two torque components.
    With a ``lean`` (:class:`LeanReference`) the tilt branch tracks ``lean(x, x_dot, x_ref,
    theta_ref)`` instead of the constant ``theta_ref`` (the branch API is unchanged: only the
    reference argument of :meth:`FuzzyBranch.step` differs).
    """

    def __init__(self, name: str, tilt: FuzzyBranch, wheel: FuzzyBranch, fusion: TorqueFusion,
                 description: str = '', *, lean: LeanReference | None = None) -> None:
        self.name = name
        self.tilt = tilt
        self.wheel = wheel
        self.fusion = fusion
        self.description = description
        self.lean = lean
        #: learning rates held at 0 per branch whatever is set later (the node honours it too)
        self.frozen_eta: dict[str, tuple[str, ...]] = {'tilt': (), 'wheel': ()}

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restore initial parameters (eq 10 jitter from ``rng``) and clear the fall latch."""
        self.tilt.reset(rng)
        self.wheel.reset(rng)
        self.fusion.reset()

    def compute(self, obs: Observation, ref: Reference) -> float:
        """Total wheel torque command, N*m (adapts both branches).

        Driven: the lean loop gets ``x_dot - x_dot_ref`` for ``x_dot``, the wheel branch
        :func:`wheel_branch_inputs` (inlined here: the same three subtractions).
        """
        x = obs.x_m
        v_err = obs.x_dot_mps - ref.x_dot_mps
        theta = obs.theta_rad
        theta_ref = ref.theta_rad
        if self.lean is not None:
            theta_ref = self.lean(x, v_err, ref.x_m, theta_ref)
        u_theta = self.tilt.step2(theta, obs.theta_dot_radps, theta_ref)
        x_drive = ref.x_drive_m                             # wheel_branch_inputs, inlined
        u_x = self.wheel.step2(x - x_drive, v_err, ref.x_m - x_drive)
        return self.fusion.fuse(u_theta, u_x, theta)

    def telemetry(self) -> dict[str, float]:
        """Learning parameters of both branches (+ branch errors/outputs) for the figures."""
        out = self.tilt.get_parameters()
        out.update(self.wheel.get_parameters())
        return out


_CONTROLLER_OPTIONS = ('eta_w', 'eta_c', 'eta_sigma', 'alpha', 'error_rate_weight',
                       'error_rate_weight_tilt', 'error_rate_weight_wheel', 'prior', 'prior_q',
                       'prior_r', 'seed',
                       'adapt', 'eta_file', 'position_loop', 'lean_k_x', 'lean_k_v',
                       'lean_max_deg', 'wheel_antecedents')


def _prior_weights(value: Any) -> tuple[float, float, float, float]:
    try:
        q = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        q = ()
    if len(q) != 4 or not all(math.isfinite(v) and v >= 0.0 for v in q):
        msg = f'prior_q must be 4 finite weights >= 0 (x, x_dot, theta, theta_dot), got {value!r}'
        raise LearningError(msg)
    return q  # type: ignore[return-value]


def make_fuzzy_controller(name: str, learner: str, scenario: Any, **options: Any,
                          ) -> FuzzyController:
    """Build a two-branch fuzzy controller; ``options`` override the documented presets.

    Options: ``eta_w, eta_c, eta_sigma`` (both branches, as in the paper), ``alpha``,
    ``error_rate_weight`` (both) or ``error_rate_weight_tilt``/``_wheel``, ``prior`` (bool; no LQR
    prior if False), ``prior_q`` (4 LQR weights of the prior), ``prior_r``, ``seed``,
    ``adapt`` (bool), ``eta_file`` (ROS parameters YAML of etas),
    ``position_loop`` (bool; default :data:`DFLC_POSITION_LOOP`, always False for
    ``dflc-literal``): the tilt branch tracks :class:`LeanReference` (``lean_k_x`` rad/m,
    ``lean_k_v`` rad/(m/s), ``lean_max_deg``) and ``wheel_antecedents`` (bool, default
    ``not position_loop``) False fixes the wheel centres/spreads at the prior
    (wheel ``eta_c = eta_sigma = 0``, applied after every eta option; docs/dflc.md).
    """
    unknown = sorted(set(options) - set(_CONTROLLER_OPTIONS))
    if unknown:
        msg = (f'{name}: unknown option(s) {", ".join(unknown)}; '
               f'known: {", ".join(_CONTROLLER_OPTIONS)}')
        raise LearningError(msg)
    alpha = _finite('alpha', options.get('alpha', ALPHA))
    use_prior = bool(options.get('prior', True))
    prior_q = _prior_weights(options.get('prior_q', PRIOR_Q))
    prior_r = _finite('prior_r', options.get('prior_r', PRIOR_R), positive=True)
    position_loop = bool(options.get('position_loop',
                                     DFLC_POSITION_LOOP and learner != 'dflc-literal'))
    wheel_antecedents = bool(options.get('wheel_antecedents', not position_loop))
    lean = None
    if position_loop:
        lean = LeanReference(options.get('lean_k_x', LEAN_K_X),
                             options.get('lean_k_v', LEAN_K_V),
                             math.radians(_finite('lean_max_deg', options.get(
                                 'lean_max_deg', math.degrees(LEAN_MAX_RAD)), positive=True)))
    branches = {}
    for branch in BRANCHES:
        opts = branch_options(branch, learner, scenario if use_prior else None, alpha,
                              prior_q=prior_q, prior_r=prior_r)
        if not use_prior and learner != 'dflc-literal':
            opts['u_max'] = _branch_u_max(branch, scenario, alpha)
        if 'eta_file' in options:
            opts.update(load_eta(options['eta_file'], branch))
        for key in ('eta_w', 'eta_c', 'eta_sigma'):
            if key in options:
                opts[key] = options[key]
        for key in ('error_rate_weight', f'error_rate_weight_{branch}'):
            if key in options:
                opts['error_rate_weight'] = options[key]
        if branch == 'wheel' and not wheel_antecedents:
            opts['eta_c'] = 0.0
            opts['eta_sigma'] = 0.0
        opts['seed'] = int(options.get('seed', scenario.seed if scenario is not None else 0))
        branches[branch] = FuzzyBranch(**opts)
        branches[branch].adapt = bool(options.get('adapt', True))
    fall = math.radians(float(scenario.fall_limit_deg)) if scenario is not None else math.inf
    fusion = TorqueFusion(alpha, _torque_limit(scenario), fall)
    controller = FuzzyController(name, branches['tilt'], branches['wheel'], fusion, lean=lean)
    if not wheel_antecedents:
        controller.frozen_eta['wheel'] = ('eta_c', 'eta_sigma')
    return controller


def make_dflc_controller(scenario: Any, **options: Any) -> FuzzyController:
    """Registry ``dflc``: working DFLC (LQR prior, branch saturations; docs/dflc.md)."""
    ctl = make_fuzzy_controller('dflc', 'dflc', scenario, **options)
    ctl.description = 'DFLC, working variant, default learning rates (data/default_eta.yaml)'
    return ctl


def make_dflc_literal_controller(scenario: Any, **options: Any) -> FuzzyController:
    """Registry ``dflc-literal``: the paper as written (w(0) ~ U(+-1e-3), Table 1 etas, G = 1)."""
    ctl = make_fuzzy_controller('dflc-literal', 'dflc-literal', scenario, **options)
    ctl.description = 'DFLC exactly as in the paper (no prior, no extra gains)'
    return ctl


def make_mjaya_dflc_controller(scenario: Any, **options: Any) -> FuzzyController:
    """Registry ``mjaya-dflc``: working DFLC with the MJaya-tuned etas of data/tuned_eta.yaml.

    Falls back to the default etas (and says so in ``description``) when the file is absent.
    """
    path = Path(options.pop('eta_file', TUNED_ETA_FILE))
    if path.is_file():
        ctl = make_fuzzy_controller('mjaya-dflc', 'dflc', scenario, eta_file=path, **options)
        ctl.description = f'DFLC, working variant, MJaya-tuned learning rates from {path}'
    else:
        ctl = make_fuzzy_controller('mjaya-dflc', 'dflc', scenario, **options)
        ctl.description = (f'DFLC, working variant; NOTE: {path} not found, using the DEFAULT '
                           'learning rates (not tuned)')
    return ctl


def make_t1fnn_controller(scenario: Any, **options: Any) -> FuzzyController:
    """Registry ``t1fnn``: full-grid T1FNN in both branches, same conditions as ``dflc``."""
    ctl = make_fuzzy_controller('t1fnn', 't1fnn', scenario, **options)
    ctl.description = 'T1FNN baseline (9-rule full grid per branch), LQR prior, default etas'
    return ctl


def make_fcmac_controller(scenario: Any, **options: Any) -> FuzzyController:
    """Registry ``fcmac``: FCMAC in both branches, same conditions as ``dflc``."""
    ctl = make_fuzzy_controller('fcmac', 'fcmac', scenario, **options)
    ctl.description = 'FCMAC baseline (2 layers x 3x3 Gaussian blocks per branch), LQR prior'
    return ctl
