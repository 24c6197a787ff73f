"""Motor map: torque -> PWM (dead-zone + back-EMF compensation) and its inverse for the board."""

from __future__ import annotations

import numpy as np
import pytest

from balancebot_bridge import motor_map as mm


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_round_trip_within_one_pwm_step(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params = mm.MotorParams(back_emf_compensation=True)
    step = params.full_duty_torque_nm / (params.pwm_max - params.pwm_dead_zone)
    for _ in range(2000):
        w = float(rng.uniform(-15.0, 15.0))
        # Torques the motors can produce at this speed (full duty is the limit).
        hi = 2 * mm.duty_to_torque(1.0, w, params)
        lo = 2 * mm.duty_to_torque(-1.0, w, params)
        tau = float(rng.uniform(lo, hi)) if hi > 0 > lo else 0.0
        pwm = mm.torque_to_pwm(tau, (w, w), params)
        assert all(abs(v) <= params.pwm_max for v in pwm)
        assert pwm[0] == 0 or abs(pwm[0]) > params.pwm_dead_zone
        back = mm.pwm_to_torque(pwm, (w, w), params)
        # one PWM count changes the torque by at most step * (V + k|w|)/V
        tol = step * (1 + params.k * abs(w) / params.effective_voltage_v)
        assert abs(back - tau) <= tol


@pytest.mark.parametrize('seed', [0, 1])
def test_linear_map_inverts_ideal_board_motors(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params = mm.MotorParams()  # default: linear map, no back-EMF compensation
    step = params.full_duty_torque_nm / (params.pwm_max - params.pwm_dead_zone)
    for tau in rng.uniform(-2.0, 2.0, size=2000):
        w = float(rng.uniform(-15.0, 15.0))  # ignored by both sides
        pwm = mm.torque_to_pwm(float(tau), (w, w), params)
        back = mm.pwm_to_torque(pwm, (w, w), params, back_emf=False)
        assert abs(back - tau) <= step / 2 + 1e-12 or (pwm == (0, 0) and abs(tau) < step)


def test_dead_zone_is_compensated_and_zero_stays_zero() -> None:
    params = mm.MotorParams(pwm_dead_zone=30)
    assert mm.torque_to_pwm(0.0, (0.0, 0.0), params) == (0, 0)
    small = mm.torque_to_pwm(0.05, (0.0, 0.0), params)
    assert small[0] > 30 and small == (small[0], small[0])
    assert mm.torque_to_pwm(-0.05, (0.0, 0.0), params) == (-small[0], -small[1])
    # Inside the dead zone the board's motors produce nothing.
    assert mm.pwm_to_torque((30, -30), (0.0, 0.0), params) == 0.0
    assert mm.pwm_to_torque((31, 31), (0.0, 0.0), params) > 0.0


def test_saturation_and_back_emf() -> None:
    params = mm.MotorParams()
    assert mm.torque_to_pwm(50.0, (0.0, 0.0), params) == (255, 255)
    assert mm.torque_to_pwm(-50.0, (0.0, 0.0), params) == (-255, -255)
    # Stall torque of both motors at full duty: 2 * 1.2 N*m * 10 V / 12 V.
    assert mm.pwm_to_torque((255, 255), (0.0, 0.0), params) == pytest.approx(2.0)
    # Spinning forward, the same torque needs more PWM (back-EMF) when compensation is on.
    comp = mm.MotorParams(back_emf_compensation=True)
    still = mm.torque_to_pwm(0.5, (0.0, 0.0), comp)[0]
    moving = mm.torque_to_pwm(0.5, (10.0, 10.0), comp)[0]
    assert moving > still
    assert mm.torque_to_pwm(0.5, (10.0, 10.0), params)[0] == still
    # ... and the board's motors deliver less at speed without it.
    assert mm.pwm_to_torque((still, still), (10.0, 10.0), params) < 0.5


def test_matches_simulator_actuator_model() -> None:
    from balancebot_sim.actuator import motor_torque
    from balancebot_sim.scenario import ActuatorParams

    params = mm.MotorParams(pwm_dead_zone=0)
    act = ActuatorParams(motor_model=True)
    for duty in (-1.0, -0.3, 0.2, 0.9):
        for w in (-8.0, 0.0, 5.0):
            pwm = round(duty * 255)
            assert mm.pwm_to_torque((pwm, pwm), (w, w), params) == pytest.approx(
                motor_torque(pwm / 255, w, act))


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'stall_torque_nm': 0.0}, 'stall_torque_nm must be finite and > 0, got 0.0'),
    ({'driver_drop_v': 12.0}, 'driver_drop_v must be in'),
    ({'pwm_dead_zone': 255}, 'pwm_dead_zone must be in'),
    ({'pwm_max': 0}, 'pwm_max must be in 1..32767'),
])
def test_invalid_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(mm.MotorMapError, match=match):
        mm.MotorParams(**kwargs)


def test_non_finite_inputs_rejected() -> None:
    with pytest.raises(mm.MotorMapError, match='torque_nm must be finite'):
        mm.torque_to_pwm(float('nan'), (0.0, 0.0), mm.MotorParams())
    with pytest.raises(mm.MotorMapError, match='wheel_speed_radps must be finite'):
        mm.pwm_to_torque((10, 10), (float('inf'), 0.0), mm.MotorParams())


def test_wheel_split_convention_and_limit() -> None:
    # dtau = tau_R - tau_L, + turns left: the right wheel pushes harder.
    assert mm.wheel_torques(1.0, 0.4, 2.0) == pytest.approx((0.3, 0.7))
    assert mm.wheel_torques(1.0, 0.0, 2.0) == (0.5, 0.5)
    # The yaw torque only gets the headroom the total leaves: no wheel beyond limit / 2.
    left, right = mm.wheel_torques(1.5, 1.0, 2.0)
    assert (left, right) == pytest.approx((0.5, 1.0))
    assert left + right == pytest.approx(1.5)
    assert mm.wheel_torques(-1.5, -1.0, 2.0) == pytest.approx((-0.5, -1.0))
    # The total alone at (or past) the limit: no yaw torque at all, the total unchanged.
    assert mm.wheel_torques(2.5, 1.0, 2.0) == (1.25, 1.25)
    with pytest.raises(mm.MotorMapError, match='yaw_nm must be finite'):
        mm.wheel_torques(0.0, float('inf'), 2.0)
    with pytest.raises(mm.MotorMapError, match='torque_limit_nm must be > 0'):
        mm.wheel_torques(0.0, 0.0, 0.0)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_split_never_exceeds_half_the_limit_per_wheel(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for tau, dtau, limit in zip(rng.uniform(-3, 3, 3000), rng.uniform(-3, 3, 3000),
                                rng.uniform(0.1, 3, 3000), strict=True):
        left, right = mm.wheel_torques(float(tau), float(dtau), float(limit))
        assert left + right == pytest.approx(tau, abs=1e-12)
        if abs(tau) <= limit:
            assert max(abs(left), abs(right)) <= 0.5 * limit + 1e-12
        # Clamped, never reversed or enlarged.
        assert abs(right - left) <= abs(dtau) + 1e-12
        assert (right - left) * dtau >= 0.0


@pytest.mark.parametrize('seed', [0, 1])
def test_yaw_torque_round_trip_through_pwm_and_board_motors(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params = mm.MotorParams()  # linear map: the ideal board motors invert it
    step = params.full_duty_torque_nm / (params.pwm_max - params.pwm_dead_zone)
    for _ in range(2000):
        tau, dtau = (float(v) for v in rng.uniform(-1.0, 1.0, 2))
        w = (float(rng.uniform(-15, 15)), float(rng.uniform(-15, 15)))
        pwm = mm.torques_to_pwm(tau, dtau, w, params)
        want_l, want_r = mm.wheel_torques(tau, dtau, params.full_duty_torque_nm)
        got_l, got_r = mm.pwm_to_wheel_torques(pwm, w, params, back_emf=False)
        for want, got, p in ((want_l, got_l, pwm[0]), (want_r, got_r, pwm[1])):
            assert abs(got - want) <= step / 4 + 1e-12 or (p == 0 and abs(want) < step / 2)
        total, yaw = mm.pwm_to_torques(pwm, w, params, back_emf=False)
        assert total == mm.pwm_to_torque(pwm, w, params, back_emf=False)
        assert yaw == pytest.approx(got_r - got_l)


def test_zero_yaw_torque_is_the_equal_split_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for comp in (False, True):
        params = mm.MotorParams(back_emf_compensation=comp)
        for tau in rng.uniform(-3.0, 3.0, 500):
            w = (float(rng.uniform(-15, 15)), float(rng.uniform(-15, 15)))
            per = float(tau) / 2
            old = tuple(mm.duty_to_pwm(mm.torque_to_duty(per, v, params), params) for v in w)
            assert mm.torques_to_pwm(float(tau), 0.0, w, params) == old
            assert mm.torque_to_pwm(float(tau), w, params) == old


def test_each_wheel_uses_its_own_speed_on_the_board() -> None:
    params = mm.MotorParams()
    # Same PWM, the right wheel spinning forward faster: less torque there (back-EMF).
    left, right = mm.pwm_to_wheel_torques((150, 150), (0.0, 10.0), params)
    assert right < left
    total, yaw = mm.pwm_to_torques((150, 150), (0.0, 10.0), params)
    assert total == pytest.approx(left + right) and yaw == pytest.approx(right - left) and yaw < 0
