"""Dask executor on a loopback LocalCluster: same results as in-process, resume works."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.evaluate import main as evaluate_main
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.executors import (
    ExecutorError,
    check_worker_numerics,
    cluster_workers,
    open_executor,
)
from balancebot_tuner.tune import main as tune_main

distributed = pytest.importorskip('distributed')


@pytest.fixture(scope='module')
def scheduler():
    """A 2-worker LocalCluster on 127.0.0.1 (dashboard on loopback too); its address."""
    with distributed.LocalCluster(host='127.0.0.1', n_workers=2, threads_per_worker=1,
                                  processes=True, dashboard_address='127.0.0.1:0',
                                  silence_logs=logging.ERROR) as cluster:
        assert cluster.scheduler_address.startswith('tcp://127.0.0.1:')
        yield cluster.scheduler_address


@pytest.mark.parametrize('engine', ['batch', 'scalar'])
def test_engine_costs_identical_on_dask_and_in_process(scheduler, engine):
    sc = [load_scenario('case1', {'duration_s': 1.0}), load_scenario('case2', {'duration_s': 1.0})]
    seeds = [0, 1, 2, 3, 4]
    with EvaluationEngine(sc, seeds, controller='lqr', workers=1) as eng:
        local = eng.evaluate_episodes(None)
    with open_executor('dask', scheduler=scheduler) as ex:
        assert cluster_workers(ex, 1) == 2
        with EvaluationEngine(sc, seeds, controller='lqr', executor=ex, engine=engine,
                              workers=cluster_workers(ex, 1)) as eng:
            remote = eng.evaluate_episodes(None)
            assert eng.episodes_run == 10
    np.testing.assert_allclose(local, remote, rtol=0, atol=1e-9)


def test_evaluate_cli_own_local_cluster_same_metrics(capsys):
    base = ['--controller', 'lqr', '--seeds', '3', '--set', 'duration_s=1', '--json']
    assert evaluate_main(base) == 0
    local = json.loads(capsys.readouterr().out)
    assert evaluate_main([*base, '--executor', 'dask', '--workers', '2']) == 0
    remote = json.loads(capsys.readouterr().out)
    for key in ('tilt_rmse_deg', 'x_rms_m', 'effort_integral_nms', 'fell'):
        assert remote[key] == local[key]


def test_tune_on_dask_resumes(scheduler, tmp_path):
    out = tmp_path / 'run'
    args = ['--scenario', 'case1', '--runner', 'balancebot_tuner.evaluation:surrogate_runner',
            '--population', '4', '--iterations', '3', '--seeds', '2', '--no-progress',
            '--no-plots', '--out', str(out), '--executor', 'dask', '--scheduler', scheduler]
    assert tune_main(args) == 0
    first = json.loads((out / 'summary.json').read_text())
    assert tune_main([*args[:-4], '--workers', '1']) == 0          # same run, in-process
    local = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert local['resumed'] and local['episodes_run_this_process'] == 0
    assert local['j_best'] == first['j_best']
    (out / 'checkpoint.json').unlink()                              # journal-only resume
    assert tune_main(args) == 0
    again = json.loads((out / 'summary.json').read_text())
    assert again['episodes_run_this_process'] == 0 and again['j_best'] == first['j_best']


def test_workers_whose_numpy_rounds_differently_are_refused():
    check_worker_numerics({'tcp://127.0.0.1:1': [], 'tcp://127.0.0.1:2': []})
    with pytest.raises(ExecutorError, match=r'127.0.0.1:2.*exp.*NPY_DISABLE_CPU_FEATURES=X86_V4'):
        check_worker_numerics({'tcp://127.0.0.1:1': [], 'tcp://127.0.0.1:2': ['exp']})


def test_a_worker_with_another_blas_core_type_is_reported(monkeypatch):
    from balancebot_tuner import executors

    monkeypatch.setenv('OPENBLAS_CORETYPE', 'SkylakeX')
    assert executors._worker_numerics('SkylakeX') == executors._worker_numerics('SkylakeX')
    assert not any('OPENBLAS' in n for n in executors._worker_numerics('SkylakeX'))
    assert any("OPENBLAS_CORETYPE='SkylakeX' (client 'Haswell')" in n
               for n in executors._worker_numerics('Haswell'))
