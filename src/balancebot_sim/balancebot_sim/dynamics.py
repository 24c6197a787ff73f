"""Nonlinear sagittal-plane dynamics of the two-wheel self-balancing robot (paper Section 2).

State ``s = [x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s), REP-103 axes: ``x`` forward,
``theta`` = pitch about +y (positive = body top leaning forward). The derivation (Euler-Lagrange,
which Table 2 masses go where, where the motor torque acts) is in ``docs/model.md``.

The yaw ``psi`` (about +z, positive = turning left) is a decoupled extra degree of freedom driven
by the differential wheel torque ``dtau = tau_R - tau_L`` (:func:`yaw_propagate`); the sagittal
model does not see it (docs/model.md, "Yaw").

Everything here broadcasts over leading batch dimensions: ``state`` may be ``(4,)`` or
``(..., 4)`` and ``u`` a scalar or an array of the batch shape, so the tuner can integrate many
episodes at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

STATE_DIM = 4
IX, IXD, ITH, ITHD = range(STATE_DIM)
STATE_NAMES = ('x_m', 'x_dot_mps', 'theta_rad', 'theta_dot_radps')


class PlantParamsError(ValueError):
    """A plant parameter is out of its physical range."""


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters (defaults: paper Table 2; damping values are ours, see docs/model.md).

    Attributes
    ----------
    body_mass_kg : M_p, pendulum/body mass, lumped at ``com_distance_m`` above the axle.
    chassis_mass_kg : M_c, chassis/train mass; translates with the axle (does not tilt).
    com_distance_m : l, axle to body centre of gravity.
    wheel_radius_m : r.
    wheel_mass_kg : M_w, mass of ONE wheel (two wheels).
    wheel_base_m : D, distance between the wheels (only used for yaw/encoders, not sagittal).
    gravity_mps2 : g.
    body_inertia_com_kgm2 : J_B about the body CoM. Table 2 gives J_p = M_p l^2 about the axle,
        i.e. a point mass, so the default is 0 (J_p is then exactly M_p l^2).
    wheel_inertia_kgm2 : J_w of ONE wheel about its axle; None means Table 2's M_w r^2 / 2.
    damping_x_nspm : D_x, viscous translational damping (rolling resistance), N*s/m.
    damping_theta_nmspr : D_theta, viscous damping on the body rate, N*m*s/rad.
    yaw_inertia_kgm2 : I_psi, total yaw inertia about the vertical axis through the axle midpoint,
        kg*m^2; None derives it from the Table 2 geometry (:attr:`yaw_inertia_total`).
    damping_yaw_nmspr : D_psi, viscous yaw damping, N*m*s/rad; None derives it from the rolling
        resistance, ``D_x D^2 / 4`` (:attr:`yaw_damping`).

    """

    body_mass_kg: float = 0.52
    chassis_mass_kg: float = 1.80
    com_distance_m: float = 0.25
    wheel_radius_m: float = 0.04
    wheel_mass_kg: float = 0.10
    wheel_base_m: float = 0.14
    gravity_mps2: float = 9.80
    body_inertia_com_kgm2: float = 0.0
    wheel_inertia_kgm2: float | None = None
    damping_x_nspm: float = 0.05
    damping_theta_nmspr: float = 0.002
    yaw_inertia_kgm2: float | None = None
    damping_yaw_nmspr: float | None = None

    def __post_init__(self) -> None:
        positive = ('body_mass_kg', 'com_distance_m', 'wheel_radius_m', 'gravity_mps2')
        for name in positive:
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                msg = f'plant parameter {name} must be finite and > 0, got {value!r}'
                raise PlantParamsError(msg)
        non_negative = ('chassis_mass_kg', 'wheel_mass_kg', 'wheel_base_m',
                        'body_inertia_com_kgm2', 'damping_x_nspm', 'damping_theta_nmspr')
        for name in non_negative:
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                msg = f'plant parameter {name} must be finite and >= 0, got {value!r}'
                raise PlantParamsError(msg)
        if self.wheel_inertia_kgm2 is not None and not self.wheel_inertia_kgm2 >= 0.0:
            msg = ('plant parameter wheel_inertia_kgm2 must be >= 0, got '
                   f'{self.wheel_inertia_kgm2!r}')
            raise PlantParamsError(msg)
        if self.yaw_inertia_kgm2 is not None and not (
                np.isfinite(self.yaw_inertia_kgm2) and self.yaw_inertia_kgm2 > 0.0):
            msg = ('plant parameter yaw_inertia_kgm2 must be finite and > 0, got '
                   f'{self.yaw_inertia_kgm2!r}')
            raise PlantParamsError(msg)
        if self.damping_yaw_nmspr is not None and not (
                np.isfinite(self.damping_yaw_nmspr) and self.damping_yaw_nmspr >= 0.0):
            msg = ('plant parameter damping_yaw_nmspr must be finite and >= 0, got '
                   f'{self.damping_yaw_nmspr!r}')
            raise PlantParamsError(msg)
        if self.yaw_inertia_kgm2 is None and self.wheel_base_m == 0.0 \
                and self.wheel_mass_kg == 0.0:
            msg = ('plant yaw inertia from the geometry is 0 (wheel_base_m and wheel_mass_kg '
                   'are 0): set plant parameter yaw_inertia_kgm2')
            raise PlantParamsError(msg)

    @cached_property
    def wheel_inertia(self) -> float:
        """J_w of one wheel, kg*m^2 (Table 2: M_w r^2 / 2 = 8.0e-5)."""
        if self.wheel_inertia_kgm2 is not None:
            return self.wheel_inertia_kgm2
        return 0.5 * self.wheel_mass_kg * self.wheel_radius_m**2

    @cached_property
    def translating_mass(self) -> float:
        """Effective mass seen by x, a = M_c + M_p + 2 M_w + 2 J_w / r^2, kg (docs/model.md)."""
        return (self.chassis_mass_kg + self.body_mass_kg + 2.0 * self.wheel_mass_kg
                + 2.0 * self.wheel_inertia / self.wheel_radius_m**2)

    @cached_property
    def coupling(self) -> float:
        """Coupling b = M_p l, kg*m."""
        return self.body_mass_kg * self.com_distance_m

    @cached_property
    def body_inertia_axle(self) -> float:
        """Body inertia about the axle c = J_B + M_p l^2, kg*m^2 (Table 2's J_p when J_B = 0)."""
        return self.body_inertia_com_kgm2 + self.body_mass_kg * self.com_distance_m**2

    @cached_property
    def yaw_torque_gain(self) -> float:
        """Yaw moment per N*m of differential wheel torque, ``D / (2 r)`` (1.75 for Table 2).

        Also the factor between the yaw rate and each wheel's extra spin: the right wheel turns
        ``+psi_dot D / (2 r)`` faster than the axle midpoint's rolling rate, the left one slower.
        """
        return self.wheel_base_m / (2.0 * self.wheel_radius_m)

    @cached_property
    def yaw_inertia_total(self) -> float:
        """I_psi about the vertical axis through the axle midpoint, kg*m^2 (docs/model.md, "Yaw").

        ``yaw_inertia_kgm2`` if given, else from the Table 2 geometry (5.34e-3 for Table 2):
        chassis and body as one slab of width D across the axle, ``(M_c + M_p) D^2 / 12``; each
        wheel a disc at ``D / 2``, ``M_w (D/2)^2 + M_w r^2 / 4``; and the wheels' differential
        spin, ``2 J_w (D / (2 r))^2``. The tilted body's ``M_p l^2 sin^2 theta`` is neglected.
        """
        if self.yaw_inertia_kgm2 is not None:
            return self.yaw_inertia_kgm2
        d = self.wheel_base_m
        m_w = self.wheel_mass_kg
        slab = (self.chassis_mass_kg + self.body_mass_kg) * d * d / 12.0
        r = self.wheel_radius_m
        k = self.yaw_torque_gain
        wheels = 2.0 * (m_w * 0.25 * d * d + 0.25 * m_w * r * r)
        spin = 2.0 * self.wheel_inertia * k * k
        return slab + wheels + spin

    @cached_property
    def yaw_damping(self) -> float:
        """D_psi, N*m*s/rad: ``damping_yaw_nmspr`` or the rolling resistance ``D_x D^2 / 4``.

        D_x split over the two wheels, each moving at ``+-psi_dot D / 2``: a moment
        ``2 (D_x / 2) (D / 2)^2 psi_dot`` (2.45e-4 N*m*s/rad for the defaults).
        """
        if self.damping_yaw_nmspr is not None:
            return self.damping_yaw_nmspr
        return 0.25 * self.damping_x_nspm * self.wheel_base_m * self.wheel_base_m


def _accelerations(params: PlantParams, x_dot, theta, theta_dot, u,  # noqa: PLR0917
                   body_torque, body_force, sin=np.sin, cos=np.cos):
    """(x_ddot, theta_ddot) of the model in docs/model.md; floats (math) or arrays (numpy)."""
    a = params.translating_mass
    b = params.coupling
    c = params.body_inertia_axle
    sin_t = sin(theta)
    cos_t = cos(theta)
    rhs_x = (u / params.wheel_radius_m + b * sin_t * theta_dot * theta_dot
             - params.damping_x_nspm * x_dot + body_force)
    rhs_t = (b * params.gravity_mps2 * sin_t - u - params.damping_theta_nmspr * theta_dot
             + body_torque + body_force * params.com_distance_m * cos_t)
    m12 = b * cos_t
    det = a * c - m12 * m12
    return (c * rhs_x - m12 * rhs_t) / det, (a * rhs_t - m12 * rhs_x) / det


def accelerations(params: PlantParams, state, u: float, body_torque: float = 0.0,
                  body_force: float = 0.0) -> tuple[float, float]:
    """``(x_ddot, theta_ddot)`` for ONE state (pure floats, no numpy), m/s^2 and rad/s^2.

    Same model as :func:`dynamics`; used per step by the simulator (accelerometer model).
    """
    return _accelerations(params, float(state[IXD]), float(state[ITH]), float(state[ITHD]),
                          float(u), float(body_torque), float(body_force), math.sin, math.cos)


def dynamics(t: float, state: ArrayLike, u: ArrayLike, params: PlantParams,  # noqa: PLR0917
             body_torque: ArrayLike = 0.0, body_force: ArrayLike = 0.0) -> NDArray[np.float64]:
    r"""Right-hand side ``ds/dt = f(t, s, u, params)`` of the nonlinear model (docs/model.md).

    Parameters
    ----------
    t : float
        Time, s (the model is time invariant; kept for the ``f(t, x, u, params)`` convention).
    state : array_like
        ``[..., 4]`` state ``[x, x_dot, theta, theta_dot]``.
    u : array_like
        Total motor torque applied by the body-mounted motors to the wheels, N*m
        (both wheels together; its reaction ``-u`` acts on the body). Positive drives forward.
    params : PlantParams
        Plant parameters.
    body_torque : array_like
        External torque on the body about +y (impulse disturbance), N*m.
    body_force : array_like
        External horizontal force on the body CoM along +x (fan, push), N.

    Returns
    -------
    ``[..., 4]`` time derivative.

    Notes
    -----
    With ``a, b, c`` from :class:`PlantParams`:

    .. math::
        a\ddot x + b\cos\theta\,\ddot\theta
            = u/r + b\sin\theta\,\dot\theta^2 - D_x\dot x + F

        b\cos\theta\,\ddot x + c\ddot\theta
            = b g\sin\theta - u - D_\theta\dot\theta + \tau_d + F l\cos\theta

    """
    del t
    s = np.asarray(state, dtype=float)
    x_ddot, theta_ddot = _accelerations(
        params, s[..., IXD], s[..., ITH], s[..., ITHD], np.asarray(u, dtype=float),
        np.asarray(body_torque, dtype=float), np.asarray(body_force, dtype=float))
    out = np.empty(np.broadcast_shapes(s.shape, (*np.shape(x_ddot), STATE_DIM)))
    out[..., IX] = s[..., IXD]
    out[..., IXD] = x_ddot
    out[..., ITH] = s[..., ITHD]
    out[..., ITHD] = theta_ddot
    return out


def _rk4_scalar(state: ArrayLike, u: float, params: PlantParams, h: float,  # noqa: PLR0917
                substeps: int, body_torque: float, body_force: float) -> NDArray[np.float64]:
    """Pure-float RK4 for one unbatched state: ~20x faster than numpy on 4-element arrays.

    Same equations as :func:`_accelerations`, inlined with the constant terms hoisted.
    """
    x, v, th, w = (float(z) for z in state)
    a = params.translating_mass
    b = params.coupling
    c = params.body_inertia_axle
    ac = a * c
    bb = b * b
    bg = b * params.gravity_mps2
    dx = params.damping_x_nspm
    dth = params.damping_theta_nmspr
    fx0 = u / params.wheel_radius_m + body_force  # constant part of rhs_x
    ft0 = body_torque - u  # constant part of rhs_t
    fl = body_force * params.com_distance_m
    sin, cos = math.sin, math.cos

    def acc(v: float, th: float, w: float) -> tuple[float, float]:
        s_t = sin(th)
        c_t = cos(th)
        rhs_x = fx0 + b * s_t * w * w - dx * v
        rhs_t = bg * s_t + ft0 - dth * w + fl * c_t
        m12 = b * c_t
        inv = 1.0 / (ac - bb * c_t * c_t)
        return (c * rhs_x - m12 * rhs_t) * inv, (a * rhs_t - m12 * rhs_x) * inv

    h2 = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        a1, b1 = acc(v, th, w)
        v2, w2 = v + h2 * a1, w + h2 * b1
        a2, b2 = acc(v2, th + h2 * w, w2)
        v3, w3 = v + h2 * a2, w + h2 * b2
        a3, b3 = acc(v3, th + h2 * w2, w3)
        v4, w4 = v + h * a3, w + h * b3
        a4, b4 = acc(v4, th + h * w3, w4)
        x += h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        th += h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        v += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        w += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return np.array([x, v, th, w])


def rk4_step(state: ArrayLike, u: ArrayLike, params: PlantParams,  # noqa: PLR0917
             dt: float, substeps: int = 4, t: float = 0.0, body_torque: ArrayLike = 0.0,
             body_force: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Advance ``state`` by ``dt`` seconds with ``substeps`` classic RK4 steps (ZOH on all inputs).

    An unbatched ``(4,)`` state with scalar inputs takes a pure-float path; batched states
    ``(..., 4)`` (inputs broadcasting to the batch shape) take the numpy path. Both evaluate the
    same :func:`_accelerations`.
    """
    if not dt > 0.0 or substeps < 1:
        msg = f'rk4_step needs dt > 0 and substeps >= 1, got dt={dt!r}, substeps={substeps!r}'
        raise ValueError(msg)
    h = dt / substeps
    s = np.asarray(state, dtype=float)
    if s.shape == (STATE_DIM,) and np.ndim(u) == 0 and np.ndim(body_torque) == 0 \
            and np.ndim(body_force) == 0:
        return _rk4_scalar(s, float(u), params, h, substeps, float(body_torque), float(body_force))
    for i in range(substeps):
        ti = t + i * h
        k1 = dynamics(ti, s, u, params, body_torque, body_force)
        k2 = dynamics(ti + 0.5 * h, s + 0.5 * h * k1, u, params, body_torque, body_force)
        k3 = dynamics(ti + 0.5 * h, s + 0.5 * h * k2, u, params, body_torque, body_force)
        k4 = dynamics(ti + h, s + h * k3, u, params, body_torque, body_force)
        s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


def yaw_acceleration(yaw_rate_radps: float, yaw_torque_nm: float,
                     params: PlantParams) -> float:
    """``psi_ddot = (D/(2r) dtau - D_psi psi_dot) / I_psi``, rad/s^2 (docs/model.md, "Yaw")."""
    return ((params.yaw_torque_gain * yaw_torque_nm - params.yaw_damping * yaw_rate_radps)
            / params.yaw_inertia_total)


@lru_cache(maxsize=64)   # a = D_psi / I and Ts are fixed: the same z every period
def _phi2(z: float) -> float:
    """``(z - 1 + exp(-z)) / z^2`` = sum_n (-z)^n / (n + 2)!, accurate also for small z."""
    if abs(z) < 0.5:  # series; 18 terms: the remainder is below 1e-16 relative
        term = total = 0.5
        for n in range(1, 18):
            term *= -z / (n + 2)
            total += term
        return total
    return (z + math.expm1(-z)) / (z * z)


def yaw_propagate(yaw_rad: float, yaw_rate_radps: float, yaw_torque_nm: float,
                  params: PlantParams, t_s: float) -> tuple[float, float]:
    """Exact ``(psi, psi_dot)`` after ``t_s`` seconds with the differential torque held (ZOH).

    ``I psi_dd = k dtau - c psi_d`` with ``a = c / I``, ``b = k dtau / I``:
    ``psi_d(t) = psi_d0 + (b - a psi_d0) t (1 - e^{-a t}) / (a t)`` and
    ``psi(t) = psi0 + psi_d0 t + (b - a psi_d0) t^2 phi2(a t)``, exact also for ``a = 0``.
    """
    inertia = params.yaw_inertia_total
    a = params.yaw_damping / inertia
    b = params.yaw_torque_gain * yaw_torque_nm / inertia
    z = a * t_s
    e1 = t_s if z == 0.0 else -t_s * math.expm1(-z) / z
    drive = b - a * yaw_rate_radps
    return (yaw_rad + yaw_rate_radps * t_s + drive * t_s * t_s * _phi2(z),
            yaw_rate_radps + drive * e1)


def total_energy(state: ArrayLike, params: PlantParams) -> NDArray[np.float64]:
    """Kinetic + potential energy, J (conserved with zero damping and zero input)."""
    s = np.asarray(state, dtype=float)
    x_dot, theta, theta_dot = s[..., IXD], s[..., ITH], s[..., ITHD]
    kinetic = (0.5 * params.translating_mass * x_dot**2
               + params.coupling * np.cos(theta) * x_dot * theta_dot
               + 0.5 * params.body_inertia_axle * theta_dot**2)
    potential = params.coupling * params.gravity_mps2 * np.cos(theta)
    return kinetic + potential


def linearize(params: PlantParams) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Analytic Jacobians ``(A, B)`` of :func:`dynamics` at the upright equilibrium (eq 3).

    ``B`` is for the motor torque ``u`` (N*m).
    """
    a = params.translating_mass
    b = params.coupling
    c = params.body_inertia_axle
    r = params.wheel_radius_m
    g = params.gravity_mps2
    dx = params.damping_x_nspm
    dth = params.damping_theta_nmspr
    det = a * c - b * b
    A = np.zeros((STATE_DIM, STATE_DIM))
    A[IX, IXD] = 1.0
    A[ITH, ITHD] = 1.0
    # x_ddot = (c*rhs_x - b*rhs_t)/det ; theta_ddot = (a*rhs_t - b*rhs_x)/det, linearized.
    A[IXD, IXD] = -c * dx / det
    A[IXD, ITH] = -b * b * g / det
    A[IXD, ITHD] = b * dth / det
    A[ITHD, IXD] = b * dx / det
    A[ITHD, ITH] = a * b * g / det
    A[ITHD, ITHD] = -a * dth / det
    B = np.zeros((STATE_DIM, 1))
    B[IXD, 0] = (c / r + b) / det
    B[ITHD, 0] = -(a + b / r) / det
    return A, B


def discretize_zoh(A: ArrayLike, B: ArrayLike,
                   dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH discretization (eq 17): ``A_d = e^{A T}``, ``B_d = int_0^T e^{A s} B ds``."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


def unstable_pole(params: PlantParams) -> float:
    """Open-loop unstable pole without damping, closed form sqrt(a b g / (a c - b^2)), 1/s."""
    a = params.translating_mass
    b = params.coupling
    c = params.body_inertia_axle
    return float(np.sqrt(a * b * params.gravity_mps2 / (a * c - b * b)))
