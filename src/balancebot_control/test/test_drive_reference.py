"""Controllers track a moving reference: x_dot - x_dot_ref; x - x_drive for the wheel branch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.learning import wheel_branch_inputs
from balancebot_control.registry import make_controller
from balancebot_sim.scenario import load_scenario


@pytest.fixture(scope='module')
def case1():
    return load_scenario('case1')


def _run(ctl, observations, references):
    ctl.reset(np.random.default_rng(7))
    return [ctl.compute(o, r) for o, r in zip(observations, references, strict=True)]


def _obs(k, x, v):
    return Observation(0.01 * k, x, v, math.radians(2.0) * math.cos(k / 20), 0.1 * math.sin(k / 9))


@pytest.mark.parametrize('name', ['lqr', 'pid', 'dflc', 't1fnn', 'fcmac'])
def test_moving_frame_gives_the_standing_commands(name, case1):
    """Driving at v with x_ref = d + v t equals standing at the same errors (Galilean check)."""
    n, v, d = 150, 0.3, 2.0
    err = [0.02 * math.sin(k / 15) for k in range(n)]
    verr = [0.05 * math.cos(k / 11) for k in range(n)]
    standing = _run(make_controller(name, case1), [_obs(k, err[k], verr[k]) for k in range(n)],
                    [Reference()] * n)
    x_ref = [d + v * 0.01 * k for k in range(n)]
    moving = _run(make_controller(name, case1),
                  [_obs(k, x_ref[k] + err[k], v + verr[k]) for k in range(n)],
                  [Reference(x_m=x_ref[k], x_dot_mps=v, x_drive_m=x_ref[k]) for k in range(n)])
    np.testing.assert_allclose(moving, standing, rtol=0, atol=1e-9)
    # Without the velocity reference the same motion gives other commands (the test can fail).
    ignored = _run(make_controller(name, case1),
                   [_obs(k, x_ref[k] + err[k], v + verr[k]) for k in range(n)],
                   [Reference(x_m=x_ref[k], x_drive_m=x_ref[k]) for k in range(n)])
    assert np.max(np.abs(np.subtract(ignored, standing))) > 1e-3


@pytest.mark.parametrize('x', [0.0, -0.0, 0.137, -3.5e-7, 1e300])
def test_wheel_branch_inputs_at_the_defaults_are_the_raw_values(x):
    for v in (0.0, -0.0, 0.42):
        for x_ref in (0.0, 0.05):
            out = wheel_branch_inputs(x, v, x_ref)
            assert out == (x, v, x_ref)
            assert [math.copysign(1.0, a) for a in out] == [math.copysign(1.0, b)
                                                            for b in (x, v, x_ref)]


def test_wheel_branch_inputs_driven():
    assert wheel_branch_inputs(3.25, 0.35, 3.0, 0.3, 3.0) == pytest.approx((0.25, 0.05, 0.0))
    assert wheel_branch_inputs(3.25, 0.35, 3.05, 0.3, 3.0) == pytest.approx((0.25, 0.05, 0.05))
