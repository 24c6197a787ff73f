"""Drive core: limits, shaper, yaw-rate PI, wheel yaw rate, torque headroom (no ROS)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from balancebot_control.drive import (
    DriveError,
    DriveLimits,
    DriveReference,
    VelocityShaper,
    YawRateController,
    limit_yaw_torque,
    yaw_rate_from_wheels,
)


def test_importable_without_rclpy(monkeypatch):
    monkeypatch.setitem(sys.modules, 'rclpy', None)
    monkeypatch.delitem(sys.modules, 'balancebot_control.drive', raising=False)
    import balancebot_control.drive as mod

    assert mod.VelocityShaper is not None


def test_default_limits_and_lean():
    lim = DriveLimits()
    assert (lim.max_speed_mps, lim.max_accel_mps2) == (0.5, 0.5)
    assert (lim.max_yaw_rate_dps, lim.max_yaw_accel_dps2) == (90.0, 180.0)
    assert math.degrees(lim.lean_rad) == pytest.approx(2.92, abs=0.01)


@pytest.mark.parametrize(('key', 'value', 'match'), [
    ('max_speed_mps', 0.0, r'max_speed_mps must be > 0 and <= 2 m/s, got 0\.0'),
    ('max_speed_mps', 2.5, r'max_speed_mps .* got 2\.5'),
    ('max_accel_mps2', -0.1, r'max_accel_mps2 .* got -0\.1'),
    ('max_accel_mps2', math.nan, r'max_accel_mps2 must be finite, got nan'),
    ('max_yaw_rate_dps', math.inf, r'max_yaw_rate_dps must be finite, got inf'),
    ('max_yaw_rate_dps', 400.0, r'max_yaw_rate_dps .* <= 360 deg/s, got 400\.0'),
    ('max_yaw_accel_dps2', 'fast', r"max_yaw_accel_dps2 must be a number, got 'fast'"),
])
def test_limits_rejected(key, value, match):
    with pytest.raises(DriveError, match=match):
        DriveLimits(**{key: value})


def test_shaper_ramps_speed_and_integrates_x():
    dt = 0.01
    shaper = VelocityShaper(DriveLimits(max_speed_mps=0.5, max_accel_mps2=0.5), x_ref0_m=0.2)
    refs = [shaper.update(0.3, 0.0, dt) for _ in range(200)]
    v = np.array([r.x_dot_mps for r in refs])
    # 0.3 m/s at 0.5 m/s^2: 0.6 s (60 steps) of ramp, then constant.
    np.testing.assert_allclose(v[:60], 0.005 * np.arange(1, 61), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[60:], 0.3, rtol=0, atol=1e-12)
    # x_ref: 0.2 + ramp area 0.5*0.3*0.6 + cruise 0.3*(2.0-0.6).
    assert refs[-1].x_m == pytest.approx(0.2 + 0.09 + 0.42, abs=1e-9)
    assert all(r.yaw_rate_radps == 0.0 for r in refs)


def test_shaper_clips_command_and_decelerates():
    shaper = VelocityShaper()
    for _ in range(300):
        ref = shaper.update(5.0, 10.0, 0.01)
    assert ref.x_dot_mps == pytest.approx(0.5)
    assert ref.yaw_rate_radps == pytest.approx(math.radians(90.0))
    prev = ref.x_dot_mps
    for _ in range(50):
        ref = shaper.update(-5.0, 0.0, 0.01)
        assert prev - ref.x_dot_mps == pytest.approx(0.005, abs=1e-12)
        prev = ref.x_dot_mps


def test_shaper_yaw_rate_is_acceleration_limited():
    shaper = VelocityShaper()
    w = [shaper.update(0.0, math.radians(45.0), 0.01).yaw_rate_radps for _ in range(40)]
    # 45 deg/s at 180 deg/s^2: 0.25 s to reach it.
    assert math.degrees(w[0]) == pytest.approx(1.8)
    assert math.degrees(w[23]) == pytest.approx(43.2)
    assert math.degrees(w[24]) == pytest.approx(45.0)
    assert math.degrees(w[-1]) == pytest.approx(45.0)


def test_shaper_reset_and_reference():
    shaper = VelocityShaper()
    shaper.update(0.4, 0.5, 0.1)
    shaper.reset(1.5)
    assert shaper.reference == DriveReference(1.5, 0.0, 0.0)


@pytest.mark.parametrize(('args', 'match'), [
    ((math.nan, 0.0, 0.01), r'speed_cmd_mps must be finite, got nan'),
    ((0.0, math.inf, 0.01), r'yaw_rate_cmd_radps must be finite, got inf'),
    ((0.0, 0.0, 0.0), r'dt_s must be > 0 s, got 0\.0'),
    ((0.0, 0.0, -0.01), r'dt_s must be > 0 s, got -0\.01'),
])
def test_shaper_rejects_bad_input(args, match):
    with pytest.raises(DriveError, match=match):
        VelocityShaper().update(*args)


def test_shaper_rejects_bad_limits_object():
    with pytest.raises(DriveError, match='must be a DriveLimits, got dict'):
        VelocityShaper({'max_speed_mps': 1.0})  # type: ignore[arg-type]


def test_yaw_pi_law():
    ctl = YawRateController(kp_nms_per_rad=0.1, ki_nm_per_rad=2.0, torque_limit_nm=1.0)
    u1 = ctl.step(1.0, 0.5, 0.01)
    assert u1 == pytest.approx(0.1 * 0.5 + 2.0 * 0.005)
    u2 = ctl.step(1.0, 0.5, 0.01)
    assert u2 == pytest.approx(0.1 * 0.5 + 2.0 * 0.010)
    assert ctl.integral_rad == pytest.approx(0.010)
    ctl.reset()
    assert ctl.integral_rad == 0.0


def test_yaw_pi_anti_windup():
    ctl = YawRateController(kp_nms_per_rad=0.1, ki_nm_per_rad=1.0, torque_limit_nm=0.2)
    for _ in range(500):
        assert ctl.step(10.0, 0.0, 0.01) == 0.2
    # Saturated toward the error: the integral stopped once the output reached the limit.
    assert ctl.integral_rad < 0.2
    # An error of the other sign unwinds at once (no long saturated tail).
    assert ctl.step(0.0, 1.0, 0.01) < 0.0


def test_yaw_pi_step_limit_override():
    ctl = YawRateController(torque_limit_nm=2.0)
    assert ctl.step(100.0, 0.0, 0.01, torque_limit_nm=0.3) == 0.3
    assert ctl.step(-100.0, 0.0, 0.01, torque_limit_nm=0.0) == 0.0
    with pytest.raises(DriveError, match=r'step torque_limit_nm .* got -1\.0'):
        ctl.step(0.0, 0.0, 0.01, torque_limit_nm=-1.0)


def test_yaw_pi_tracks_the_yaw_model_with_dead_zone():
    # I psi'' = (D/2r) dtau_applied - c psi', per-wheel dead zone dz/2 at zero total torque.
    inertia, lever, c, dz, dt = 5e-3, 1.75, 1e-3, 0.05, 0.01
    ctl = YawRateController()
    w, ref = 0.0, math.radians(45.0)
    for _ in range(300):  # 3 s, 10 substeps per sample
        dtau = ctl.step(ref, w, dt)
        half = abs(dtau) / 2.0
        applied = math.copysign(2.0 * max(0.0, half - dz / 2.0), dtau)
        for _ in range(10):
            w += dt / 10 * (lever * applied - c * w) / inertia
    assert w == pytest.approx(ref, rel=1e-3)


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'kp_nms_per_rad': -1.0}, r'kp_nms_per_rad must be >= 0 .* got -1\.0'),
    ({'ki_nm_per_rad': math.nan}, r'ki_nm_per_rad must be finite, got nan'),
    ({'torque_limit_nm': 0.0}, r'torque_limit_nm must be > 0 .* got 0\.0'),
])
def test_yaw_pi_rejects_bad_gains(kwargs, match):
    with pytest.raises(DriveError, match=match):
        YawRateController(**kwargs)


def test_yaw_pi_rejects_bad_step():
    with pytest.raises(DriveError, match=r'yaw_rate_radps must be finite, got nan'):
        YawRateController().step(0.0, math.nan, 0.01)


def test_yaw_rate_from_wheels_sign_and_scale():
    # Turning left (+z): the right wheel is faster.
    assert yaw_rate_from_wheels(9.0, 11.0, 0.04, 0.14) == pytest.approx(0.04 * 2.0 / 0.14)
    assert yaw_rate_from_wheels(11.0, 9.0, 0.04, 0.14) < 0.0
    # The common (pitch) part cancels.
    assert yaw_rate_from_wheels(5.0, 5.0, 0.04, 0.14) == 0.0
    with pytest.raises(DriveError, match=r'wheel_base_m must be > 0 .* got 0\.0'):
        yaw_rate_from_wheels(0.0, 0.0, 0.04, 0.0)
    with pytest.raises(DriveError, match=r'left_radps must be finite'):
        yaw_rate_from_wheels(math.inf, 0.0, 0.04, 0.14)


@pytest.mark.parametrize('tau', [-2.5, -2.0, -1.3, -0.2, 0.0, 0.7, 1.9, 2.0, 3.0])
@pytest.mark.parametrize('dtau', [-3.0, -0.5, 0.0, 0.1, 1.0, 4.0])
def test_limit_yaw_torque_keeps_each_wheel_in_limit(tau, dtau):
    lim = 2.0
    out = limit_yaw_torque(tau, dtau, lim)
    t = min(max(tau, -lim), lim)
    assert abs((t + out) / 2.0) <= lim / 2.0 + 1e-12
    assert abs((t - out) / 2.0) <= lim / 2.0 + 1e-12
    assert abs(out) <= abs(dtau)
    assert math.copysign(1.0, out) == math.copysign(1.0, dtau) or out == 0.0
    if abs(dtau) <= lim - abs(tau):
        assert out == dtau


def test_limit_yaw_torque_values_and_errors():
    assert limit_yaw_torque(1.5, 1.0, 2.0) == 0.5
    assert limit_yaw_torque(-1.5, -1.0, 2.0) == -0.5
    assert limit_yaw_torque(2.0, 1.0, 2.0) == 0.0
    with pytest.raises(DriveError, match=r'yaw_torque_nm must be finite, got nan'):
        limit_yaw_torque(0.0, math.nan, 2.0)
    with pytest.raises(DriveError, match=r'torque_limit_nm must be > 0 .* got -2\.0'):
        limit_yaw_torque(0.0, 0.0, -2.0)
