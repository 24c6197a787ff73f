"""Batch engine vs scalar engine: same J in the evaluation engine, evaluate and tune (+resume)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.evaluate import evaluate, mismatch_scenario
from balancebot_tuner.evaluate import main as evaluate_main
from balancebot_tuner.evaluation import EvaluationEngine, EvaluationError
from balancebot_tuner.executors import ExecutorError, map_ordered, open_executor
from balancebot_tuner.mjaya import Bounds
from balancebot_tuner.tune import main as tune_main

TOL = 1e-9


def _cand(seed, n):
    lower, upper = Bounds().arrays()
    return lower + np.random.default_rng(seed).random((n, 3)) * (upper - lower)


@pytest.mark.parametrize('seed', [0, 1])
def test_engine_costs_equal_between_engines_with_mismatch(seed):
    scenarios = [load_scenario('case1', {'duration_s': 0.8}),
                 load_scenario('case2', {'duration_s': 0.6})]
    plants = [load_scenario('case1', {'duration_s': 0.8, 'plant.body_mass_kg': 0.4}),
              scenarios[1]]
    cand = _cand(seed, 3)
    out = {}
    for engine in ('batch', 'scalar'):
        with EvaluationEngine(scenarios, [seed, seed + 1], controller='dflc', workers=1,
                              engine=engine, plant_scenarios=plants) as eng:
            out[engine] = eng.evaluate_episodes(cand)
            out[engine + '_default'] = eng.evaluate_default()
    np.testing.assert_allclose(out['batch'], out['scalar'], rtol=0, atol=TOL)
    assert out['batch_default'] == pytest.approx(out['scalar_default'], abs=TOL)
    with EvaluationEngine(scenarios, [seed, seed + 1], controller='dflc', workers=1) as eng:
        nominal = eng.evaluate_episodes(cand)
    assert not np.allclose(nominal[:, 0], out['batch'][:, 0])   # the mismatch matters
    np.testing.assert_allclose(nominal[:, 1], out['batch'][:, 1], rtol=0, atol=TOL)


def _metrics_equal(a, b):
    for key, value in a.items():
        if isinstance(value, dict) and 'mean' in value:
            for stat in ('mean', 'std', 'worst'):
                if value[stat] is None:
                    assert b[key][stat] is None, key
                else:
                    assert b[key][stat] == pytest.approx(value[stat], abs=TOL), key
    assert a['fall_seeds'] == b['fall_seeds']


@pytest.mark.parametrize('controller', ['lqr', 'dflc-literal'])
def test_evaluate_identical_between_engines_and_workers(controller):
    sc = load_scenario('case2', {'duration_s': 1.5})
    mismatch = {'plant.com_distance_m': 0.2, 'actuator.dead_zone_nm': 0.03}
    ref = evaluate(controller, sc, [0, 1, 2], engine='scalar', mismatch=mismatch)
    with open_executor('process', 2) as pool:
        par = evaluate(controller, sc, [0, 1, 2], engine='batch', mismatch=mismatch,
                       executor=pool, workers=2)
    _metrics_equal(ref, par)
    assert par['mismatch'] == mismatch and par['step_time_us'] is not None


def test_evaluate_cli_mismatch_changes_only_the_plant(capsys):
    base = ['--controller', 'lqr', '--seeds', '2', '--set', 'duration_s=2', '--json']
    assert evaluate_main(base) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert evaluate_main([*base, '--mismatch', 'plant.body_mass_kg=0.364',
                              '--mismatch', 'plant.com_distance_m=0.175']) == 0
    light = json.loads(capsys.readouterr().out)
    assert light['fell'] == 2 and nominal['fell'] == 0          # issue 10: lqr falls at -30 %
    assert light['mismatch'] == {'plant.body_mass_kg': 0.364, 'plant.com_distance_m': 0.175}
    assert evaluate_main([*base, '--mismatch', 'duration_s=3']) == 2
    assert 'only keys under plant' in capsys.readouterr().err
    assert evaluate_main([*base, '--scheduler', 'tcp://127.0.0.1:1']) == 2
    assert 'needs --executor dask' in capsys.readouterr().err


def test_mismatch_scenario_and_bad_settings():
    sc = load_scenario('case1')
    assert mismatch_scenario(sc, None) is sc
    true = mismatch_scenario(sc, {'plant.body_mass_kg': 0.6, 'noise.sensor_std': 0.06})
    assert true.plant.body_mass_kg == 0.6 and true.noise.sensor_std == 0.06
    assert true.initial_state == sc.initial_state and sc.plant.body_mass_kg == 0.52
    with pytest.raises(EvaluationError, match='engine'):
        EvaluationEngine([sc], [0], engine='vector')
    with pytest.raises(EvaluationError, match='plant_scenarios'):
        EvaluationEngine([sc], [0], plant_scenarios=[sc, sc])
    with pytest.raises(ExecutorError, match='executor must be one of'), \
            open_executor('mpi', 2):
        pass


def _chunk_sum(offset, items):
    return [offset + i for i in items]


def test_map_ordered_keeps_item_order():
    items = list(range(11))
    with open_executor('process', 2) as pool:
        assert map_ordered(_chunk_sum, 100, items, pool, 3) == [100 + i for i in items]
    assert map_ordered(_chunk_sum, 1, items, None, 3) == [1 + i for i in items]


def test_tune_same_result_between_engines_and_resume_across(tmp_path):
    args = ['--scenario', 'case1', '--controller', 'dflc', '--population', '3',
            '--iterations', '2', '--seeds', '2', '--no-progress', '--no-plots', '--json',
            '--workers', '1']
    summaries = {}
    for engine in ('batch', 'scalar'):
        out = tmp_path / engine
        assert tune_main([*args, '--out', str(out), '--engine', engine]) == 0
        summaries[engine] = json.loads((out / 'summary.json').read_text())
    assert summaries['batch']['j_best'] == pytest.approx(summaries['scalar']['j_best'], abs=TOL)
    assert summaries['batch']['eta_best'] == summaries['scalar']['eta_best']
    # The scalar run's journal serves a batch resume: nothing re-run, same result.
    (tmp_path / 'scalar' / 'checkpoint.json').unlink()
    assert tune_main([*args, '--out', str(tmp_path / 'scalar'), '--engine', 'batch']) == 0
    again = json.loads((tmp_path / 'scalar' / 'summary.json').read_text())
    assert again['episodes_run_this_process'] == 0
    assert again['j_best'] == summaries['scalar']['j_best']
