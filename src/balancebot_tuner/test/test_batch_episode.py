"""Batched runner vs the scalar run_episode: every controller, falls, mixed scenarios, mismatch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from balancebot_control.registry import controller_names, make_controller
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.batch_episode import EpisodeJob, LoopBatchController, as_job, run_batch
from balancebot_tuner.episode import EpisodeError, run_episode

from balancebot_control import lqr
from balancebot_tuner import batch_episode

TOL = 1e-9
FIELDS = ('t_s', 'state', 'estimate', 'torque_cmd_nm', 'torque_applied_nm', 'final_state',
          'gyro_bias_est_radps')


@pytest.fixture(scope='module')
def scenarios():
    """case1 + case2 + experiment (DC motor, fan gusts), shortened; a mismatched case1."""
    return {'case1': load_scenario('case1', {'duration_s': 2.5}),
            'case2': load_scenario('case2', {'duration_s': 1.5}),
            'experiment': load_scenario('experiment', {'duration_s': 1.2}),
            'heavy': load_scenario('case1', {'duration_s': 2.5, 'plant.body_mass_kg': 0.7,
                                             'plant.com_distance_m': 0.3,
                                             'actuator.dead_zone_nm': 0.05})}


def assert_same(batch, scalar):
    """Same length, fall, and arrays within TOL."""
    assert len(batch) == len(scalar)
    assert batch.fallen == scalar.fallen
    assert batch.fall_time_s == scalar.fall_time_s
    assert batch.scenario == scalar.scenario
    assert batch.design_scenario == scalar.design_scenario
    assert batch.seed == scalar.seed
    assert batch.controller_name == scalar.controller_name
    for name in FIELDS:
        a, b = getattr(batch, name), getattr(scalar, name)
        assert a.shape == b.shape, name
        if a.size:
            assert float(np.max(np.abs(a - b))) <= TOL, name


def _jobs(scenarios, controller, seeds):
    plain = [EpisodeJob(scenarios[k], controller, s) for k in ('case1', 'case2', 'experiment')
             for s in seeds]
    mismatch = [EpisodeJob(scenarios['case1'], controller, s,
                           plant_scenario=scenarios['heavy']) for s in seeds]
    return plain + mismatch


@pytest.mark.parametrize('controller', controller_names())
@pytest.mark.parametrize('seeds', [(0,), (9,)])
def test_every_controller_matches_scalar(scenarios, controller, seeds):
    jobs = _jobs(scenarios, controller, seeds)
    out = run_batch(jobs)
    assert len(out) == len(jobs)
    for job, traj in zip(jobs, out, strict=True):
        ref = run_episode(job.scenario, job.controller, job.seed,
                          plant_scenario=job.plant_scenario)
        assert_same(traj, ref)


@pytest.mark.parametrize('controller', ['lqr', 'mjaya-dflc'])
def test_full_paper_episodes_match_scalar(controller):
    """Full 10 s case1 and case2 episodes (impulse at 2 s included)."""
    jobs = [EpisodeJob(load_scenario(name), controller, seed)
            for name, seed in (('case1', 3), ('case2', 5))]
    for job, traj in zip(jobs, run_batch(jobs), strict=True):
        assert len(traj) == job.scenario.steps
        assert_same(traj, run_episode(job.scenario, controller, job.seed))


def test_falls_mid_batch_and_mixed_order(scenarios):
    """dflc-literal falls at different times; interleaved controllers keep the job order."""
    jobs = []
    for s in range(4):
        jobs.append(EpisodeJob(scenarios['case2'], 'dflc-literal', s))
        jobs.append(EpisodeJob(scenarios['case1'], 'lqr', s,
                               {'q': [3.0, 30.0, 1000.0, 3.0]}))
    jobs.append(EpisodeJob(load_scenario('case1', {'initial_state.theta_deg': 50.0}),
                           'lqr', 2))                     # fallen at reset: one row
    jobs.append(EpisodeJob(load_scenario('case1', {'duration_s': 1.0, 'sample_time_s': 0.005,
                                                   'rk4_substeps': 2}), 'lqr', 1))
    out = run_batch(jobs, max_batch=3)                    # several batches per controller
    falls = [t.fall_time_s for t in out if t.fallen]
    assert len(falls) >= 4
    assert len(set(falls)) > 1                            # rows leave the batch at different steps
    for job, traj in zip(jobs, out, strict=True):
        assert_same(traj, run_episode(job.scenario, job.controller, job.seed,
                                      dict(job.controller_options or {})))
    assert len(out[-2]) == 1 and out[-2].fallen
    assert len(out[-1]) == 200                            # other Ts and sub-steps in the batch


def test_estimator_options_batched_and_fallback(scenarios):
    sc = scenarios['case1']
    jobs = [EpisodeJob(sc, 'lqr', 1, estimator_options={'filter': 'complementary'}),
            EpisodeJob(sc, 'lqr', 2, estimator_options={'accel_compensation': 'model'}),
            EpisodeJob(sc, 'lqr', 3, estimator_options={'q_angle': 0.01})]
    for job, traj in zip(jobs, run_batch(jobs), strict=True):
        ref = run_episode(sc, 'lqr', job.seed, estimator_options=dict(job.estimator_options))
        assert_same(traj, ref)


def test_mismatch_leaves_the_design_model_untouched(scenarios):
    """The controller is designed from the DESIGN scenario; only the simulated plant changes."""
    design, true = scenarios['case1'], scenarios['heavy']
    ctrl_design = make_controller('lqr', design)
    ctrl_true = make_controller('lqr', true)
    assert not np.allclose(ctrl_design.gain, ctrl_true.gain)
    mism = run_episode(design, 'lqr', 3, plant_scenario=true)
    # Same as handing over a controller built from the design scenario ...
    assert_same(mism, run_episode(design, make_controller('lqr', design), 3,
                                  plant_scenario=true))
    # ... and not the controller designed for the true plant.
    other = run_episode(true, 'lqr', 3)
    assert not np.allclose(mism.state, other.state)
    assert mism.scenario == dataclasses.replace(true, seed=3)
    assert mism.design_scenario == dataclasses.replace(design, seed=3)
    # The batch builds its controllers the same way.
    [batch] = run_batch([(design, true, 'lqr', None, 3)])
    assert_same(batch, mism)
    # Without a plant scenario the old behaviour: the true plant is the design scenario.
    plain = run_episode(design, 'lqr', 3)
    assert plain.scenario == plain.design_scenario


@pytest.mark.parametrize('runner', ['scalar', 'batch'])
def test_lqr_is_designed_on_the_design_plant(monkeypatch, scenarios, runner):
    """Both runners design the LQR on the DESIGN scenario (with the job's seed)."""
    seen = []
    original = lqr.design_lqr

    def spy(scenario, *args, **kwargs):
        seen.append(scenario)
        return original(scenario, *args, **kwargs)

    monkeypatch.setattr(lqr, 'design_lqr', spy)
    design, true = scenarios['case1'], scenarios['heavy']
    if runner == 'batch':
        run_batch([EpisodeJob(design, 'lqr', 4, plant_scenario=true)])
    else:
        run_episode(design, 'lqr', 4, plant_scenario=true)
    assert seen == [dataclasses.replace(design, seed=4)]


@pytest.mark.parametrize('controller', ['pid', 'dflc-literal', 'mjaya-dflc'])
def test_loop_adapter_matches_scalar(monkeypatch, scenarios, controller):
    """Controllers without a batched implementation go through their scalar compute per row."""
    monkeypatch.setattr(batch_episode, '_batch_controller', LoopBatchController)
    jobs = _jobs(scenarios, controller, (2,))
    for job, traj in zip(jobs, run_batch(jobs), strict=True):
        assert_same(traj, run_episode(job.scenario, controller, job.seed,
                                      plant_scenario=job.plant_scenario))


def test_loop_adapter_keep_and_bad_jobs(scenarios):
    ctrls = [make_controller('lqr', scenarios['case1']) for _ in range(3)]
    loop = LoopBatchController(ctrls)
    loop.keep(np.array([2, 0]))
    assert loop.controllers == [ctrls[2], ctrls[0]] and loop.size == 2
    with pytest.raises(EpisodeError, match='episode job must be'):
        as_job(('case1', 'lqr'))
    with pytest.raises(EpisodeError, match='max_batch'):
        run_batch([], max_batch=0)
    with pytest.raises(EpisodeError, match='seed must be an integer'):
        run_batch([EpisodeJob(scenarios['case1'], 'lqr', -1)])
