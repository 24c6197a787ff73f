"""Plant model checks: energy, RK4 vs solve_ivp, linearization, pole, ZOH, batching, impulse."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_sim.dynamics import (
    PlantParams,
    PlantParamsError,
    accelerations,
    discretize_zoh,
    dynamics,
    linearize,
    rk4_step,
    total_energy,
    unstable_pole,
)
from scipy.integrate import solve_ivp
from scipy.linalg import expm

UNDAMPED = PlantParams(damping_x_nspm=0.0, damping_theta_nmspr=0.0)


def _simulate(state, params, dt, n, substeps=4, u=0.0, body_torque=0.0, body_force=0.0):  # noqa: PLR0917
    s = np.asarray(state, dtype=float)
    out = [s]
    for k in range(n):
        s = rk4_step(s, u, params, dt, substeps, k * dt, body_torque, body_force)
        out.append(s)
    return np.array(out)


def test_table2_derived_quantities():
    p = PlantParams()
    assert p.wheel_inertia == pytest.approx(8.0e-5)  # Table 2 J_w = M_w r^2 / 2
    assert p.body_inertia_axle == pytest.approx(0.0325)  # Table 2 J_p = M_p l^2
    assert p.translating_mass == pytest.approx(1.80 + 0.52 + 2 * 0.10 + 2 * 8.0e-5 / 0.04**2)
    assert p.coupling == pytest.approx(0.52 * 0.25)


def test_plant_params_reject_bad_values():
    with pytest.raises(PlantParamsError, match='body_mass_kg'):
        PlantParams(body_mass_kg=-1.0)
    with pytest.raises(PlantParamsError, match='damping_x_nspm'):
        PlantParams(damping_x_nspm=float('nan'))


@pytest.mark.parametrize('theta0', [0.1, 0.6, 2.5])
def test_energy_conserved_without_damping_or_input(theta0):
    """RK4 (Ts = 0.01 s, 4 sub-steps) keeps the total energy within 1e-6 J over 5 s."""
    states = _simulate([0.0, 0.3, theta0, -0.5], UNDAMPED, 0.01, 500)
    energy = total_energy(states, UNDAMPED)
    drift = np.max(np.abs(energy - energy[0]))
    assert drift < 1e-6, drift
    assert np.ptp(states[:, 2]) > 0.1  # it actually moved (fell / swung)


def test_energy_decreases_with_damping():
    p = PlantParams(damping_x_nspm=0.5, damping_theta_nmspr=0.01)
    states = _simulate([0.0, 0.3, 0.3, 0.0], p, 0.01, 300)
    energy = total_energy(states, p)
    assert np.all(np.diff(energy) <= 1e-12)
    assert energy[-1] < energy[0] - 1e-3


@pytest.mark.parametrize(('u', 'tau', 'force'), [(0.0, 0.0, 0.0), (0.4, 0.0, 0.0),
                                                 (-0.3, 0.2, 1.5)])
def test_rk4_matches_solve_ivp(u, tau, force):
    p = PlantParams()
    s0 = [0.05, -0.1, math.radians(15.0), 0.2]
    n, dt = 100, 0.01
    ours = _simulate(s0, p, dt, n, 4, u, tau, force)
    t_eval = np.arange(n + 1) * dt
    ref = solve_ivp(lambda t, s: dynamics(t, s, u, p, tau, force), (0.0, n * dt), s0,
                    method='DOP853', t_eval=t_eval, rtol=1e-12, atol=1e-12)
    assert ref.success
    np.testing.assert_allclose(ours, ref.y.T, rtol=0.0, atol=1e-6)
    # fourth order: doubling the sub-steps divides the error by ~16
    finer = _simulate(s0, p, dt, n, 8, u, tau, force)
    err4 = np.max(np.abs(ours - ref.y.T))
    err8 = np.max(np.abs(finer - ref.y.T))
    assert 10.0 < err4 / err8 < 20.0, (err4, err8)


def test_linearize_matches_finite_differences():
    p = PlantParams(damping_x_nspm=0.3, damping_theta_nmspr=0.01)
    A, B = linearize(p)
    eps = 1e-6
    A_fd = np.zeros((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        A_fd[:, j] = (dynamics(0, e, 0.0, p) - dynamics(0, -e, 0.0, p)) / (2 * eps)
    B_fd = (dynamics(0, np.zeros(4), eps, p) - dynamics(0, np.zeros(4), -eps, p)) / (2 * eps)
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(B[:, 0], B_fd, rtol=1e-6, atol=1e-8)


def test_unstable_pole_closed_form_and_eig():
    p = PlantParams()
    a, b, c, g = p.translating_mass, p.coupling, p.body_inertia_axle, p.gravity_mps2
    expected = math.sqrt(a * b * g / (a * c - b * b))
    assert unstable_pole(p) == pytest.approx(expected)
    assert unstable_pole(p) == pytest.approx(7.0, abs=0.05)  # ~7.0 rad/s with Table 2
    undamped = dataclasses.replace(p, damping_x_nspm=0.0, damping_theta_nmspr=0.0)
    eig = np.linalg.eigvals(linearize(undamped)[0])
    assert np.max(eig.real) == pytest.approx(expected, rel=1e-9)
    # the defaults' damping moves the pole by less than 1 %
    assert np.max(np.linalg.eigvals(linearize(p)[0]).real) == pytest.approx(expected, rel=1e-2)


def test_zoh_matches_expm_and_fine_euler():
    p = PlantParams()
    A, B = linearize(p)
    dt = 0.01
    Ad, Bd = discretize_zoh(A, B, dt)
    np.testing.assert_allclose(Ad, expm(A * dt), rtol=1e-12, atol=1e-14)
    # Bd = integral_0^T e^{A s} B ds by fine midpoint quadrature
    n = 100
    h = dt / n
    Bq = sum(expm(A * (i + 0.5) * h) @ B for i in range(n)) * h
    np.testing.assert_allclose(Bd, Bq, rtol=1e-6, atol=1e-12)
    # a fine forward-Euler simulation of the linear model with u held agrees with the ZOH map
    x0 = np.array([0.01, 0.02, 0.05, -0.1])
    x = x0.copy()
    m = 20000
    for _ in range(m):
        x = x + (dt / m) * (A @ x + B[:, 0] * 0.7)
    np.testing.assert_allclose(x, Ad @ x0 + Bd[:, 0] * 0.7, rtol=0.0, atol=1e-6)


def test_batched_and_scalar_rk4_agree():
    rng = np.random.default_rng(5)
    p = PlantParams()
    states = rng.normal(scale=[0.1, 0.2, 0.5, 1.0], size=(7, 4))
    u = rng.normal(size=7)
    tau = rng.normal(size=7)
    force = rng.normal(size=7)
    batched = rk4_step(states, u, p, 0.01, 4, 0.0, tau, force)
    for i in range(7):
        scalar = rk4_step(states[i], float(u[i]), p, 0.01, 4, 0.0, float(tau[i]),
                          float(force[i]))
        np.testing.assert_allclose(batched[i], scalar, rtol=1e-13, atol=1e-15)


def test_accelerations_matches_dynamics():
    p = PlantParams()
    s = [0.1, -0.2, 0.4, 0.7]
    f = dynamics(0.0, s, 0.3, p, 0.1, 0.5)
    assert accelerations(p, s, 0.3, 0.1, 0.5) == pytest.approx((f[1], f[3]), rel=1e-14)


def test_rk4_step_rejects_bad_step():
    with pytest.raises(ValueError, match='dt'):
        rk4_step(np.zeros(4), 0.0, PlantParams(), 0.0)


@pytest.mark.parametrize('gravity', [1e-9, 9.8])
def test_impulse_gives_angular_momentum_kick(gravity):
    """A body torque tau over dt changes p_theta = b cos(t) x_dot + c theta_dot by tau*dt.

    p_x = a x_dot + b cos(t) theta_dot is conserved (no horizontal force, u = 0, no damping).
    The Coriolis term -b sin(t) x_dot theta_dot adds ~5e-5 of the kick over 0.02 s; with gravity
    the extra int b g sin(theta) dt is < 1 % of it.
    """
    p = dataclasses.replace(UNDAMPED, gravity_mps2=gravity)
    states = _simulate(np.zeros(4), p, 0.01, 2, 4, 0.0, 3.0, 0.0)
    x_dot, theta, theta_dot = states[-1, 1], states[-1, 2], states[-1, 3]
    p_theta = p.coupling * math.cos(theta) * x_dot + p.body_inertia_axle * theta_dot
    p_x = p.translating_mass * x_dot + p.coupling * math.cos(theta) * theta_dot
    assert p_x == pytest.approx(0.0, abs=1e-7)  # RK4 error only
    rel = 2e-4 if gravity < 1.0 else 1e-2
    assert p_theta == pytest.approx(3.0 * 0.02, rel=rel)
    assert theta_dot > 2.0  # ~2.3 rad/s kick (a / det * 0.06)
