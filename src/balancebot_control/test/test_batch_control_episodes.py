"""Batched controllers replaying closed-loop scalar episodes (balancebot_tuner.episode).

Each row is one scalar episode (its own scenario, seed, options and true plant) run by
``run_episode``; a fresh scalar controller built and reset exactly as the runner does is copied
into the batch, which is then fed the episode's recorded estimates and sample times. Its torque
commands must equal the recorded ones to 1e-9 at every step; rows leave the batch (``keep``)
when their episode ends (shorter horizon, fall), so the batch shrinks mid-run.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_control.batch_control import make_batch_controller
from balancebot_control.registry import controller_names, make_controller
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.episode import controller_rng, run_episode, with_seed

TOL = 1e-9
OPTIONS = {'lqr': [{}, {'r': 2.0}], 'pid': [{}, {'ki_theta': 2.0, 'ki_x': 0.1}]}
FUZZY_OPTIONS = [{}, {'eta_w': 5e-3, 'eta_c': 1e-3, 'eta_sigma': 1e-4}]


def _rows():
    """(design scenario, true plant scenario or None, seed) of the batch's episodes."""
    case1, case2, experiment = (load_scenario(n) for n in ('case1', 'case2', 'experiment'))
    heavy = dataclasses.replace(case1, plant=dataclasses.replace(case1.plant,
                                                                 body_mass_kg=0.6))
    short = dataclasses.replace(case2, duration_s=4.0)
    return [(case1, None, 3), (case2, None, 4), (experiment, None, 5), (case1, heavy, 6),
            (short, None, 7)]


@pytest.mark.parametrize('name', controller_names())
def test_batch_replays_scalar_episodes(name):
    rows = _rows()
    opts = OPTIONS.get(name, FUZZY_OPTIONS)
    trajs, ctls = [], []
    for b, (design, plant, seed) in enumerate(rows):
        options = opts[b % len(opts)]
        trajs.append(run_episode(design, name, seed=seed, controller_options=options,
                                 plant_scenario=plant))
        ctl = make_controller(name, with_seed(design, seed), **options)
        ctl.reset(controller_rng(seed))
        ctls.append(ctl)
    batch = make_batch_controller(ctls)
    assert batch is not None
    # commands issued: every row, except the fall sample that ends a fallen episode
    n_cmd = np.array([tr.t_s.size - (1 if tr.fallen else 0) for tr in trajs])
    assert n_cmd.min() < n_cmd.max()
    if name != 'dflc-literal':             # the paper-literal DFLC falls within 0.4 s
        assert n_cmd.max() >= 1000
    x_ref = np.array([d.x_ref_m for d, _, _ in rows])
    theta_ref = np.array([math.radians(d.theta_ref_deg) for d, _, _ in rows])
    active = np.arange(len(rows))
    worst = 0.0
    for k in range(int(n_cmd.max())):
        still = n_cmd[active] > k
        if not still.all():
            batch.keep(np.flatnonzero(still))
            active = active[still]
        t = np.array([trajs[b].t_s[k] for b in active])
        obs = np.array([trajs[b].estimate[k] for b in active])
        u = batch.compute(t, obs, x_ref[active], theta_ref[active])
        recorded = np.array([trajs[b].torque_cmd_nm[k] for b in active])
        worst = max(worst, float(np.max(np.abs(u - recorded))))
    assert worst <= TOL, f'{name}: max |u_batch - u_episode| = {worst:g}'
    assert batch.size == int(np.sum(n_cmd == n_cmd.max()))
