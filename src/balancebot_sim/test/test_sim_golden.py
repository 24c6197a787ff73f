"""Bit-identity of the planar simulator and episode runner with the yaw DOF added (issue #13).

The hashes were computed at commit 8d2da63 (before the yaw degree of freedom) from an extracted
copy of that tree, on this project's reference machine (x86-64, glibc libm, numpy from the
venv). Every existing scenario must give the same bytes: state, every sensor sample, applied
torque and disturbance load per period. A different libm could change the last bit of
``math.sin`` and so the hashes; then recompute them at 8d2da63 on that machine.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

# scenario key -> (built-in name, overrides, sha256 of the plain loop below at 8d2da63)
SIM_GOLDEN = {
    'case1': ('case1', None,
              '9ec020d608fd1991435cdf163fb599654404ad8e03603ea5820b7269df7e0689'),
    'case2': ('case2', None,
              'efda8fb597b306aa5fb2bc092ae135f92bbcb61dcb5c5f41917e5299d606c850'),
    'case1-encoderless': ('case1-encoderless', None,
                          '1e7129a6932f2823e24e9a942d1f246e838292ead74154a433fb94f492f5b6f8'),
    'experiment': ('experiment', None,
                   '93f2928579b444a4d0024fa05a30fbdfbbedbd0ade208a2b51d488575a6edbda'),
    # command delay line + DC-motor model + dead zone + unquantized sensors
    'case1-delay-motor': ('case1', {'actuator.command_delay_steps': 2,
                                    'actuator.motor_model': True,
                                    'actuator.dead_zone_nm': 0.05,
                                    'sensors.quantize': False},
                          '2b4dde8cf9a61276fe0e94523339dd3b96a991f8a90ad7a8b921d27cfb7712a7'),
}

# (controller, scenario) -> sha256 of run_episode(..., seed=3) arrays at 8d2da63
#: Controller options of the golden episodes: the mjaya-dflc defaults when the hashes were taken
#: (prior weights before the robust prior, the fair-tuned eta of commit 08360f9), so that the
#: hashes keep checking the simulator and runner rather than the controller's defaults.
GOLDEN_OPTIONS = {'mjaya-dflc': {'prior_q': [3.0, 30.0, 1000.0, 3.0], 'prior_r': 1.0,
                                 'eta_w': 0.0065487605743239094, 'eta_c': 0.0001,
                                 'eta_sigma': 1.0e-05}}
EPISODE_GOLDEN = {
    ('lqr', 'case1'): '3bef9d9e4987255592a2dab519351ce195e028396752ea68fc663b76db6d46c9',
    ('lqr', 'case2'): 'ea68a789f54f020cfd172ce500dbe055d244fa3b89f0cfc67fce7454c65280bc',
    ('mjaya-dflc', 'case1'): '52fb902fe0dcca7ab2b6fe444023df4de32a6a43c70c6645efe3a98557fd6997',
    ('mjaya-dflc', 'case2'): '8619396e9ed9d3edf3ac6f86370eba065cf8c3b57a44f5621c92c97a7312197d',
}


def _sample_bytes(s) -> bytes:
    return b''.join(np.ascontiguousarray(a).tobytes() for a in (
        np.array([s.t_s]), s.accel_mps2, s.gyro_radps, s.accel_raw, s.gyro_raw,
        s.wheel_angle_rad, s.wheel_velocity_rad_s, s.encoder_counts))


def _sim_hash(name: str, overrides) -> str:
    """Plain Simulator loop: a fixed sine torque plus a PD on the TRUE state (no estimator)."""
    sim = Simulator(load_scenario(name, overrides))
    h = hashlib.sha256()
    h.update(sim.state.tobytes())
    h.update(_sample_bytes(sim.sample))
    for k in range(sim.scenario.steps):
        x, v, th, w = sim.state.tolist()
        sim.step(0.5 * math.sin(0.37 * k) + 6.0 * th + 0.8 * w + 0.3 * x + 0.4 * v)
        h.update(sim.state.tobytes())
        h.update(_sample_bytes(sim.sample))
        h.update(np.array([sim.applied_torque_nm, sim.body_torque_nm, sim.body_force_n,
                           float(sim.fallen)]).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize('key', sorted(SIM_GOLDEN))
def test_simulator_bit_identical_to_planar_model(key):
    name, overrides, golden = SIM_GOLDEN[key]
    assert _sim_hash(name, overrides) == golden


@pytest.mark.parametrize(('controller', 'name'), sorted(EPISODE_GOLDEN))
def test_episode_bit_identical_to_planar_model(controller, name):
    episode = pytest.importorskip('balancebot_tuner.episode')
    tr = episode.run_episode(load_scenario(name), controller, seed=3,
                             controller_options=GOLDEN_OPTIONS.get(controller))
    h = hashlib.sha256()
    for a in (tr.t_s, tr.state, tr.estimate, tr.torque_cmd_nm, tr.torque_applied_nm,
              tr.final_state):
        h.update(np.ascontiguousarray(a).tobytes())
    assert not tr.fallen
    assert h.hexdigest() == EPISODE_GOLDEN[controller, name]
