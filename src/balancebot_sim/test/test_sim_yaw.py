"""Yaw degree of freedom and the drive profile (issue #13): physics, sensors, scenario, batch.

Expected values come from the equations in docs/model.md ("Yaw"), computed here independently of
the simulator's closed form (numpy exp, an RK4 of the yaw ODE, the circle geometry).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from balancebot_sim.batch import BatchSimulator, BatchSimulatorError
from balancebot_sim.dynamics import PlantParams, PlantParamsError, yaw_propagate
from balancebot_sim.scenario import (
    DriveCommand,
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from balancebot_sim.simulator import Simulator, SimulatorError
from hypothesis import given, settings
from hypothesis import strategies as st

# No noise, no bias, no disturbance, upright at rest: the sagittal state stays exactly at rest
# under a pure differential torque (tau_R + tau_L = 0), so the yaw is seen alone.
STILL = {'noise.process_std': 0.0, 'noise.sensor_std': 0.0, 'sensors.gyro_bias_dps': 0.0,
         'sensors.quantize': False, 'disturbances': [], 'initial_state.theta_deg': 0.0}


def _still(**extra):
    return load_scenario('case1', {**STILL, **extra})


# --------------------------------------------------------------------------- plant parameters

def test_yaw_inertia_from_table2_geometry():
    p = PlantParams()
    d, r = 0.14, 0.04
    slab = (1.80 + 0.52) * d**2 / 12.0
    wheels = 2.0 * (0.10 * (d / 2.0) ** 2 + 0.10 * r**2 / 4.0)
    spin = 2.0 * (0.10 * r**2 / 2.0) * (d / (2.0 * r)) ** 2
    assert p.yaw_inertia_total == pytest.approx(slab + wheels + spin, rel=1e-14)
    assert p.yaw_inertia_total == pytest.approx(5.339e-3, abs=1e-6)
    assert p.yaw_torque_gain == pytest.approx(1.75, rel=1e-15)
    assert p.yaw_damping == pytest.approx(0.05 * d**2 / 4.0, rel=1e-14)
    given = PlantParams(yaw_inertia_kgm2=0.01, damping_yaw_nmspr=0.003)
    assert (given.yaw_inertia_total, given.yaw_damping) == (0.01, 0.003)


@pytest.mark.parametrize(('kwargs', 'name'), [
    ({'yaw_inertia_kgm2': 0.0}, 'yaw_inertia_kgm2'),
    ({'yaw_inertia_kgm2': math.nan}, 'yaw_inertia_kgm2'),
    ({'damping_yaw_nmspr': -1e-3}, 'damping_yaw_nmspr'),
    ({'wheel_base_m': 0.0, 'wheel_mass_kg': 0.0}, 'yaw_inertia_kgm2'),
])
def test_plant_rejects_bad_yaw_parameters(kwargs, name):
    with pytest.raises(PlantParamsError, match=name):
        PlantParams(**kwargs)


# --------------------------------------------------------------------------- yaw physics

def test_yaw_propagate_matches_the_closed_form_and_an_rk4():
    p = PlantParams(damping_yaw_nmspr=0.004)
    inertia, k, c = p.yaw_inertia_total, p.yaw_torque_gain, p.yaw_damping
    a, b = c / inertia, k * 0.07 / inertia
    for t in (1e-4, 0.01, 0.3, 2.0):
        psi, rate = yaw_propagate(0.2, -0.5, 0.07, p, t)
        e = np.exp(-a * t)
        assert rate == pytest.approx(-0.5 * e + b / a * (1.0 - e), rel=1e-12, abs=1e-13)
        assert psi == pytest.approx(0.2 + b / a * t + (-0.5 - b / a) * (1.0 - e) / a,
                                    rel=1e-10, abs=1e-12)
    # RK4 on (psi, psi_dot), 10^4 steps over 1 s: global error ~ (a h)^4, far below 1e-12.
    y = np.array([0.2, -0.5])
    h = 1e-4
    f = lambda y: np.array([y[1], (k * 0.07 - c * y[1]) / inertia])  # noqa: E731
    for _ in range(10_000):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert yaw_propagate(0.2, -0.5, 0.07, p, 1.0) == pytest.approx(tuple(y), rel=1e-11)


def test_zero_damping_gives_constant_yaw_acceleration():
    """D_psi = 0: psi_dd = D/(2r) dtau / I exactly, so psi = 1/2 psi_dd t^2, psi_dot = psi_dd t."""
    sc = _still(**{'plant.damping_yaw_nmspr': 0.0})
    sim = Simulator(sc)
    dtau = 0.02
    acc = sc.plant.yaw_torque_gain * dtau / sc.plant.yaw_inertia_total
    for k in range(1, 51):
        sim.step(0.0, dtau)
        t = k * sc.sample_time_s
        assert sim.yaw_rate_radps == pytest.approx(acc * t, rel=1e-12)
        assert sim.yaw_rad == pytest.approx(0.5 * acc * t * t, rel=1e-12)
        assert sim.applied_yaw_torque_nm == dtau
    assert sim.state.tolist() == [0.0, 0.0, 0.0, 0.0]  # the sagittal state did not move
    assert sim.applied_torque_nm == 0.0


def test_constant_differential_torque_reaches_the_steady_yaw_rate():
    """Steady state dtau D/(2r) / D_psi; after 20 time constants I/D_psi the gap is e^-20."""
    damping = 0.01
    sc = _still(**{'plant.damping_yaw_nmspr': damping, 'duration_s': 20.0})
    tau_c = sc.plant.yaw_inertia_total / damping  # 0.534 s
    sim = Simulator(sc)
    dtau = -0.004
    steady = dtau * sc.plant.yaw_torque_gain / damping
    n = math.ceil(20.0 * tau_c / sc.sample_time_s)
    for _ in range(n):
        sim.step(0.0, dtau)
    assert steady == pytest.approx(-0.7, rel=1e-12)
    assert sim.yaw_rate_radps == pytest.approx(steady, rel=3.0 * math.exp(-20.0))
    assert sim.yaw_rate_radps < 0.0 and sim.yaw_rad < 0.0  # negative dtau turns right


def test_ideal_actuator_splits_the_pair_per_wheel_and_saturates_each_wheel():
    sc = _still(**{'duration_s': 1.0})
    sim = Simulator(sc)
    sim.step(0.6, 0.2)  # tau_R = 0.4, tau_L = 0.2: well inside each wheel's 1 N*m
    assert sim.applied_torque_nm == pytest.approx(0.6, abs=1e-15)
    assert sim.applied_yaw_torque_nm == pytest.approx(0.2, abs=1e-15)
    sim.step(2.0, 1.0)  # tau_R = 1.5 -> 1.0 (half the 2 N*m pair limit), tau_L = 0.5
    assert sim.applied_torque_nm == pytest.approx(1.5, abs=1e-15)
    assert sim.applied_yaw_torque_nm == pytest.approx(0.5, abs=1e-15)
    sim.step(0.0, -3.0)  # both wheels saturate in opposite directions
    assert sim.applied_torque_nm == 0.0
    assert sim.applied_yaw_torque_nm == pytest.approx(-2.0, abs=1e-15)


def test_dead_zone_is_per_wheel():
    """dead_zone 0.1 N*m on the pair = 0.05 N*m on each wheel."""
    sim = Simulator(_still(**{'actuator.dead_zone_nm': 0.1}))
    sim.step(0.0, 0.08)  # each wheel 0.04 < 0.05
    assert sim.applied_yaw_torque_nm == 0.0
    sim.step(0.0, 0.3)  # each wheel 0.15 -> 0.10
    assert sim.applied_yaw_torque_nm == pytest.approx(0.2, abs=1e-15)


def test_motor_back_emf_brakes_the_yaw():
    """DC-motor model: the back-EMF gives a differential torque against the yaw rate.

    Equal duty on both wheels while yawing left: the right wheel spins faster relative to the
    body, so it gives less torque.
    """
    sc = _still(**{'actuator.motor_model': True, 'plant.damping_yaw_nmspr': 0.0,
                   'actuator.pwm_levels': 0})
    sim = Simulator(sc)
    sim.step(0.0, 0.2)
    assert sim.applied_yaw_torque_nm > 0.0  # at rest the duty difference gives +dtau
    rate = sim.yaw_rate_radps
    sim.step(0.4, 0.0)
    assert sim.applied_yaw_torque_nm < 0.0
    # each wheel: tau = 1/2 N |d| k (V - k w) / R, w_R - w_L = 2 rate D/(2r)
    from balancebot_sim.actuator import motor_constants
    mc = motor_constants(sc.actuator)
    duty = 0.4 / mc.full_duty_torque_nm
    expected = -0.5 * 2 * duty * mc.k_nm_per_a**2 * 2.0 * rate * sc.plant.yaw_torque_gain \
        / mc.resistance_ohm
    assert sim.applied_yaw_torque_nm == pytest.approx(expected, rel=1e-9)


def test_command_delay_carries_the_differential_torque():
    sim = Simulator(_still(**{'actuator.command_delay_steps': 2}))
    applied = []
    for dtau in (0.1, 0.2, 0.0, 0.0):
        sim.step(0.0, dtau)
        applied.append(sim.applied_yaw_torque_nm)
    assert applied == [0.0, 0.0, pytest.approx(0.1), pytest.approx(0.2)]


def test_yaw_leaves_the_sagittal_motion_unchanged_with_the_ideal_actuator():
    """Same noise, same total command, with and without a turn: sagittal equal to rounding.

    tau_R + tau_L = tau to 1 ulp; the yaw moves only in the second run.
    """
    sc = load_scenario('drive')

    def run(turn):
        sim = Simulator(sc)
        xs = []
        for k in range(sc.steps):
            x, v, th, w = sim.state.tolist()
            sim.step(6.0 * th + 0.8 * w + 0.3 * x + 0.4 * v, 0.01 * math.sin(0.01 * k) * turn)
            xs.append(sim.state)
        return np.array(xs), sim

    flat, sim0 = run(0.0)
    turned, sim1 = run(1.0)
    assert sim0.yaw_rad == 0.0 and sim0.position_xy_m[1] == 0.0
    assert abs(sim1.yaw_rad) > 0.5
    np.testing.assert_allclose(turned, flat, rtol=0.0, atol=1e-9)


def test_non_finite_yaw_command_is_rejected():
    sim = Simulator(_still())
    with pytest.raises(SimulatorError, match='yaw_torque_nm'):
        sim.step(0.0, math.nan)


# --------------------------------------------------------------------------- world position

def test_position_is_the_sagittal_x_until_the_first_turn():
    sc = load_scenario('case1', {'initial_state.x_m': 0.25})
    sim = Simulator(sc)
    for _ in range(200):
        x, v, th, w = sim.state.tolist()
        sim.step(6.0 * th + 0.8 * w + 0.3 * x + 0.4 * v)
        assert sim.position_xy_m == (sim.state[0], 0.0)


def test_constant_speed_and_yaw_rate_trace_a_circle():
    """Constant speed and yaw rate: a circle of radius R = v / omega, within the derived bound.

    v = 0.3 m/s (no rolling resistance keeps it), one period of dtau then none (no yaw damping
    keeps the rate, ~45 deg/s). The mid-period heading rule moves v Ts along the chord direction
    instead of the chord 2 R sin(omega Ts / 2): per period an error eps ~ R (omega Ts)^3 / 24
    along a direction that turns by omega Ts, so after n periods |error| <= eps / sin(omega Ts/2).
    """
    sc = _still(**{'initial_state.x_dot_mps': 0.3, 'plant.damping_x_nspm': 0.0,
                   'plant.damping_yaw_nmspr': 0.0, 'duration_s': 20.0})
    sim = Simulator(sc)
    sim.step(0.0, 0.24)
    omega = sim.yaw_rate_radps
    assert math.degrees(omega) == pytest.approx(45.0, rel=0.01)
    sim.step(0.0, 0.0)
    v, ts = 0.3, sc.sample_time_s
    radius = v / omega
    psi0 = sim.yaw_rad
    px, py = sim.position_xy_m
    centre = (px - radius * math.sin(psi0), py + radius * math.cos(psi0))
    eps = v * ts - 2.0 * radius * math.sin(0.5 * omega * ts)
    bound = eps / math.sin(0.5 * omega * ts) + 1e-10
    worst = 0.0
    for k in range(1, 1501):
        sim.step(0.0, 0.0)
        psi = psi0 + k * omega * ts
        exact = (centre[0] + radius * math.sin(psi), centre[1] - radius * math.cos(psi))
        worst = max(worst, math.dist(sim.position_xy_m, exact))
    assert sim.yaw_rate_radps == omega
    assert sim.state[1] == v and sim.state[2] == 0.0
    assert sim.yaw_rad == pytest.approx(psi, rel=1e-12)
    assert sim.yaw_rad > 2.0 * math.pi  # went round more than once
    assert worst <= bound
    assert bound < 1e-5


# --------------------------------------------------------------------------- sensors

def test_encoders_split_by_the_yaw_and_their_difference_is_psi_d_over_r():
    sc = _still(**{'plant.damping_yaw_nmspr': 0.002})
    sim = Simulator(sc)
    d, r, ts = sc.plant.wheel_base_m, sc.plant.wheel_radius_m, sc.sample_time_s
    prev = 0.0
    for k in range(300):
        sim.step(0.1 * math.sin(0.05 * k), 0.03 * math.cos(0.02 * k))
        s = sim.sample
        x, _, th, _ = sim.state.tolist()
        left, right = s.wheel_angle_rad
        assert right - left == pytest.approx(sim.yaw_rad * d / r, rel=1e-12, abs=1e-15)
        assert 0.5 * (left + right) == pytest.approx(x / r - th, rel=1e-12, abs=1e-15)
        vl, vr = s.wheel_velocity_rad_s
        # encoder yaw rate = mean yaw rate over the period
        assert r * (vr - vl) / d == pytest.approx((sim.yaw_rad - prev) / ts, rel=1e-9,
                                                  abs=1e-12)
        prev = sim.yaw_rad


def test_quantized_encoders_differ_by_the_yaw_within_one_count():
    sc = load_scenario('case1', {'noise.sensor_std': 0.0, 'plant.damping_yaw_nmspr': 0.002})
    sim = Simulator(sc)
    cpr = sc.sensors.encoder_counts_per_rev
    d, r = sc.plant.wheel_base_m, sc.plant.wheel_radius_m
    for _ in range(200):
        x, v, th, w = sim.state.tolist()
        sim.step(6.0 * th + 0.8 * w + 0.3 * x + 0.4 * v, 0.02)
        counts = sim.sample.encoder_counts
        expected = sim.yaw_rad * d / r * cpr / (2.0 * math.pi)
        assert abs((counts[1] - counts[0]) - expected) <= 1.0
    assert counts[1] - counts[0] > 100


def test_gyro_and_accelerometer_see_the_turn():
    """Upright at 0.3 m/s while turning: gyro z = psi_dot, x = 0, accelerometer y = v psi_dot.

    theta = 0 stays exact without rolling resistance; accelerometer y is the centripetal term.
    """
    sc = _still(**{'initial_state.x_dot_mps': 0.3, 'plant.damping_x_nspm': 0.0,
                   'plant.damping_yaw_nmspr': 0.003})
    sim = Simulator(sc)
    for _ in range(100):
        s = sim.step(0.0, 0.03)
        assert sim.state[2] == 0.0
        assert s.gyro_radps[2] == pytest.approx(sim.yaw_rate_radps, rel=1e-15)
        assert s.gyro_radps[0] == 0.0
        assert s.accel_mps2[1] == pytest.approx(0.3 * sim.yaw_rate_radps, rel=1e-15)


def test_gyro_projects_the_yaw_rate_on_the_tilted_body():
    """Held at theta (no gravity, no command): omega_body = (-psi_d sin, 0, psi_d cos)."""
    th = math.radians(20.0)
    sc = _still(**{'initial_state.theta_deg': 20.0, 'plant.gravity_mps2': 1e-300,
                   'plant.damping_yaw_nmspr': 0.0})
    sim = Simulator(sc)
    sim.step(0.0, 0.05)
    s = sim.step(0.0, 0.0)
    rate = sim.yaw_rate_radps
    assert sim.state[2] == pytest.approx(th, abs=1e-12)
    assert s.gyro_radps[0] == pytest.approx(-rate * math.sin(th), rel=1e-9)
    assert s.gyro_radps[2] == pytest.approx(rate * math.cos(th), rel=1e-9)
    assert s.gyro_radps[0] < 0.0  # forward lean, left turn: the body x axis sees -z rotation


# --------------------------------------------------------------------------- determinism

def test_same_seed_same_trajectory_with_yaw():
    sc = load_scenario('drive', {'seed': 11})

    def run(sim):
        out = []
        for k in range(sc.steps):
            x, v, th, w = sim.state.tolist()
            s = sim.step(6.0 * th + 0.8 * w + 0.3 * x + 0.4 * v, 0.02 * math.sin(0.02 * k))
            out.append(np.concatenate([sim.state, [sim.yaw_rad, sim.yaw_rate_radps],
                                       sim.position_xy_m, s.gyro_radps, s.accel_mps2,
                                       s.wheel_angle_rad, s.wheel_velocity_rad_s]))
        return np.array(out)

    sim = Simulator(sc)
    first = run(sim)
    sim.reset()
    again = run(sim)
    other = run(Simulator(sc))
    assert np.array_equal(first, again) and np.array_equal(first, other)
    assert abs(first[-1, 4]) > 0.1
    assert not np.array_equal(first, run(Simulator(load_scenario('drive', {'seed': 12}))))


# --------------------------------------------------------------------------- scenario

def test_drive_scenario_is_the_issue_profile():
    sc = load_scenario('drive')
    assert sc.name == 'drive'
    assert sc.duration_s == 14.0 and sc.initial_state.theta_deg == 3.0
    assert sc.drive_change_times == (0.0, 1.0, 4.0, 6.0, 10.0)
    assert [(c.speed_mps, c.yaw_rate_dps) for c in sc.drive] == [
        (0.0, 0.0), (0.3, 0.0), (0.3, 45.0), (0.3, 0.0), (0.0, 0.0)]
    (push,) = sc.disturbances
    assert (push.t_s, push.duration_s, push.torque_nm, push.kind) == (8.0, 0.02, 3.0, 'pulse')
    # the rest is case1
    case1 = load_scenario('case1')
    assert (sc.plant, sc.actuator, sc.noise, sc.sensors) == (
        case1.plant, case1.actuator, case1.noise, case1.sensors)
    for name in ('case1', 'case2', 'case1-encoderless', 'experiment'):
        assert load_scenario(name).drive == ()


def test_drive_command_at_is_piecewise_constant():
    sc = scenario_from_dict({'drive': [{'t_s': 1.0, 'speed_mps': 0.2},
                                       {'t_s': 2.5, 'speed_mps': -0.1, 'yaw_rate_dps': 90.0},
                                       {'t_s': 4.0}]})
    rad90 = math.radians(90.0)
    cases = [(0.0, (0.0, 0.0)), (0.999, (0.0, 0.0)), (1.0, (0.2, 0.0)), (2.0, (0.2, 0.0)),
             (2.5, (-0.1, rad90)), (3.999, (-0.1, rad90)), (4.0, (0.0, 0.0)),
             (100.0, (0.0, 0.0))]
    for t, expected in cases:
        assert sc.drive_command_at(t) == expected, t
    assert Scenario().drive_command_at(5.0) == (0.0, 0.0)
    assert Scenario().drive_change_times == ()


@pytest.mark.parametrize(('drive', 'key'), [
    ([{'t_s': 0.0}, {'t_s': 0.0}], 'drive.1.t_s'),
    ([{'t_s': 0.0}, {'t_s': 2.0}, {'t_s': 1.0}], 'drive.2.t_s'),
    ([{'t_s': -0.5}], 'drive.0.t_s'),
    ([{'t_s': 0.0}, {'t_s': 1.0, 'speed_mps': 2.5}], 'drive.1.speed_mps'),
    ([{'t_s': 0.0, 'yaw_rate_dps': -361.0}], 'drive.0.yaw_rate_dps'),
    ([{'t_s': 0.0, 'speed_mps': math.nan}], 'drive.0.speed_mps'),
    ([{'t_s': 0.0, 'speed': 0.1}], 'drive.0.speed'),
    ([{'speed_mps': 0.1}], 'drive.0.t_s'),
    ([0.3], 'drive.0'),
    ({'t_s': 0.0}, 'drive'),
])
def test_bad_drive_profiles_name_the_key(drive, key):
    with pytest.raises(ScenarioError, match=rf'scenario key {key}\b'):
        load_scenario('case1', {'drive': drive})


@pytest.mark.parametrize(('key', 'value'), [
    ('plant.yaw_inertia_kgm2', 0.0), ('plant.yaw_inertia_kgm2', -1.0),
    ('plant.damping_yaw_nmspr', -0.1), ('plant.damping_yaw_nmspr', 'x'),
])
def test_bad_yaw_plant_values_name_the_key(key, value):
    with pytest.raises(ScenarioError, match=key):
        load_scenario('case1', {key: value})


def test_drive_scenario_round_trips(tmp_path):
    sc = load_scenario('drive', {'plant.yaw_inertia_kgm2': 0.006, 'drive.2.yaw_rate_dps': -30.0})
    assert sc.drive[2] == DriveCommand(t_s=4.0, speed_mps=0.3, yaw_rate_dps=-30.0)
    assert scenario_from_dict(scenario_to_dict(sc)) == sc
    dump_scenario(sc, tmp_path / 'd.yaml')
    assert load_scenario(tmp_path / 'd.yaml') == sc


DRIVE_KEYS = [f'drive.{i}.{f}' for i in range(5) for f in ('t_s', 'speed_mps', 'yaw_rate_dps')]


@settings(max_examples=150, deadline=None)
@given(key=st.sampled_from(DRIVE_KEYS),
       value=st.one_of(st.none(), st.booleans(), st.integers(-10**4, 10**4),
                       st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3)))
def test_any_drive_value_either_loads_or_names_the_key(key, value):
    try:
        sc = load_scenario('drive', {key: value})
    except ScenarioError as exc:
        assert key in str(exc)
    else:
        assert scenario_from_dict(scenario_to_dict(sc)) == sc
        times = sc.drive_change_times
        assert all(b > a for a, b in itertools.pairwise(times))


# --------------------------------------------------------------------------- batch engine

def test_batch_engine_refuses_a_drive_scenario():
    with pytest.raises(BatchSimulatorError, match=r"'drive'.*use --engine scalar"):
        BatchSimulator([load_scenario('case1'), load_scenario('drive')])
    BatchSimulator([load_scenario('case1'), load_scenario('drive', {'drive': []})])


def test_position_follows_the_heading_after_the_yaw_rate_returns_to_zero():
    """After a turn whose rate ends at exactly 0 the robot drives along the new heading.

    No yaw damping: +dtau then -dtau for one period each brings the rate back to exactly 0.
    """
    sc = _still(**{'initial_state.x_dot_mps': 0.2, 'plant.damping_x_nspm': 0.0,
                   'plant.damping_yaw_nmspr': 0.0})
    sim = Simulator(sc)
    sim.step(0.0, 0.6)
    sim.step(0.0, -0.6)
    assert sim.yaw_rate_radps == 0.0
    psi = sim.yaw_rad
    assert psi > 0.01
    start = sim.position_xy_m
    for _ in range(100):
        sim.step(0.0, 0.0)
    assert sim.yaw_rad == psi
    moved = (sim.position_xy_m[0] - start[0], sim.position_xy_m[1] - start[1])
    dist = 0.2 * 100 * sc.sample_time_s
    assert moved == pytest.approx((dist * math.cos(psi), dist * math.sin(psi)), rel=1e-12)
