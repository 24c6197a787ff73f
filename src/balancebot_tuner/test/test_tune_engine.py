"""Evaluation engine determinism, tune CLI outputs, checkpoint/journal, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import yaml
from balancebot_sim.scenario import Scenario, load_scenario
from balancebot_tuner.checkpoint import CheckpointError, EpisodeJournal, write_json_atomic
from balancebot_tuner.evaluation import EvaluationEngine, surrogate_runner
from balancebot_tuner.mjaya import Bounds, MJaya, MJayaConfig, run_optimizer
from balancebot_tuner.tune import main

SURROGATE = 'balancebot_tuner.evaluation:surrogate_runner'


def _candidates(seed: int, n: int = 5) -> np.ndarray:
    lower, upper = Bounds().arrays()
    return lower + np.random.default_rng(seed).random((n, 3)) * (upper - lower)


@pytest.mark.parametrize('seed', [0, 1])
def test_engine_bit_identical_across_workers_and_executors(seed: int) -> None:
    cand = _candidates(seed, 7)
    results = []
    for kwargs in ({'workers': 1}, {'workers': 2}, {'executor': ThreadPoolExecutor(3),
                                                    'workers': 3}):
        with EvaluationEngine([Scenario()], [4, 5, 6], runner=surrogate_runner,
                              **kwargs) as eng:
            results.append(eng.evaluate_episodes(cand))
            assert eng.episodes_run == 7 * 3
    for other in results[1:]:
        np.testing.assert_array_equal(results[0], other)


def test_engine_real_episodes_identical_for_1_and_2_workers() -> None:
    scenario = load_scenario('case1', overrides={'duration_s': 0.3})
    cand = _candidates(3, 2)
    out = []
    for workers in (1, 2):
        with EvaluationEngine([scenario], [0, 1], controller='dflc', workers=workers) as eng:
            out.append(eng.evaluate_batch(cand))
    np.testing.assert_array_equal(out[0], out[1])
    assert np.all(np.isfinite(out[0]))


def test_engine_cache_and_callback() -> None:
    seen: list[tuple[str, float]] = []
    eng = EvaluationEngine([Scenario()], [1, 2], runner=surrogate_runner, workers=1,
                           on_result=seen.extend)
    cand = _candidates(0, 3)
    first = eng.evaluate_batch(cand)
    again = eng.evaluate_batch(np.vstack([cand, cand[:1]]))
    np.testing.assert_array_equal(again[:3], first)
    assert again[3] == first[0]
    assert eng.episodes_run == 6 and eng.cache_hits == 8 and len(seen) == 6
    # a fresh engine fed the cache re-runs nothing
    eng2 = EvaluationEngine([Scenario()], [1, 2], runner=surrogate_runner, workers=1,
                            cache=dict(seen))
    np.testing.assert_array_equal(eng2.evaluate_batch(cand), first)
    assert eng2.episodes_run == 0


@pytest.mark.parametrize('seed', [0, 1])
def test_mjaya_improves_surrogate_through_engine(seed: int) -> None:
    with EvaluationEngine([Scenario()], [0, 1], runner=surrogate_runner, workers=1) as eng:
        opt = MJaya(Bounds(), MJayaConfig(population=8, iterations=8),
                    np.random.default_rng(seed))
        result = run_optimizer(opt, eng.evaluate_batch)
    assert result.best_j < result.history[0].mean_j
    assert result.evaluations == 64


def _tune_args(out: Path, *extra: str) -> list[str]:
    return ['--scenario', 'case1', '--population', '4', '--iterations', '5', '--seeds', '2',
            '--out', str(out), '--runner', SURROGATE, '--workers', '1', '--no-progress',
            *extra]


def test_cli_json_shape_and_outputs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    copy = tmp_path / 'shipped' / 'tuned_eta.yaml'
    assert main([*_tune_args(tmp_path / 'run'), '--json', '--params-copy', str(copy)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(summary) >= {'j_best', 'j_default', 'eta_best', 'evaluations', 'seconds',
                            'params_file'}
    assert summary['evaluations'] == 20
    assert set(summary['eta_best']) == {'eta_w', 'eta_c', 'eta_sigma'}
    params = yaml.safe_load(Path(summary['params_file']).read_text())
    for node in ('tilt_dflc', 'wheel_dflc'):
        assert params[node]['ros__parameters'] == pytest.approx(summary['eta_best'])
    assert yaml.safe_load(copy.read_text()) == params
    run = tmp_path / 'run'
    for name in ('history.json', 'history.csv', 'convergence.png', 'eta_trajectory.png',
                 'checkpoint.json', 'episodes.jsonl'):
        assert (run / name).stat().st_size > 0, name
    hist = json.loads((run / 'history.json').read_text())
    assert len(hist['iterations']) == 5
    assert hist['iterations'][-1]['best_ever_j'] == pytest.approx(summary['j_best'])
    csv_rows = (run / 'history.csv').read_text().strip().splitlines()
    assert len(csv_rows) == 1 + 20


def test_cli_rejects_checkpoint_of_other_settings(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    assert main(_tune_args(tmp_path, '--no-plots')) == 0
    assert main([*_tune_args(tmp_path, '--no-plots'), '--optimizer-seed', '5']) == 2
    assert 'different settings' in capsys.readouterr().err
    assert main([*_tune_args(tmp_path, '--no-plots'), '--weight', 'q_z=1']) == 2


def test_cli_refuses_to_resume_a_checkpoint_of_other_code(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(_tune_args(tmp_path, '--no-plots')) == 0
    ckpt_path = tmp_path / 'checkpoint.json'
    ckpt = json.loads(ckpt_path.read_text())
    ckpt['code_fingerprint'] = '000000000000'
    ckpt_path.write_text(json.dumps(ckpt))
    assert main(_tune_args(tmp_path, '--no-plots')) == 2
    assert 'sources changed' in capsys.readouterr().err
    assert main([*_tune_args(tmp_path, '--no-plots'), '--fresh']) == 0


def test_atomic_write_and_torn_journal(tmp_path: Path) -> None:
    target = tmp_path / 'c.json'
    write_json_atomic(target, {'a': 1})
    write_json_atomic(target, {'a': 2})
    assert json.loads(target.read_text()) == {'a': 2}
    assert [p.name for p in tmp_path.iterdir()] == ['c.json']
    with pytest.raises(ValueError, match='Out of range float'):
        write_json_atomic(target, {'a': float('nan')})
    assert json.loads(target.read_text()) == {'a': 2}
    journal = EpisodeJournal(tmp_path / 'e.jsonl')
    journal.append([('k1', 1.0)])
    with journal.path.open('a') as fh:
        fh.write('{"key": "k2", "j"')          # killed mid-line
    journal.append([('k3', 3.0)])
    assert journal.load() == {'k1': 1.0, 'k3': 3.0}
    with pytest.raises(CheckpointError, match=r'bad\.json'):
        from balancebot_tuner.checkpoint import read_json
        (tmp_path / 'bad.json').write_text('{')
        read_json(tmp_path / 'bad.json')


def _journal_lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


@pytest.mark.parametrize('kill_after_lines', [7, 19])
def test_resume_after_kill_loses_no_finished_episode(tmp_path: Path,
                                                     kill_after_lines: int) -> None:
    out = tmp_path / 'killed'
    args = [sys.executable, '-m', 'balancebot_tuner.tune',
            *_tune_args(out, '--no-plots', '--json', '--controller-option',
                        'surrogate_delay_s=0.05')]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=os.environ.copy())
    journal = out / 'episodes.jsonl'
    deadline = time.monotonic() + 60.0
    while _journal_lines(journal) < kill_after_lines and time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f'tune exited early: {proc.stderr.read().decode()}')
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(EpisodeJournal(journal).load())
    total = (4 * 5 + 1) * 2                         # candidates + the default eta, x 2 seeds
    assert kill_after_lines <= done_before < total
    resumed = subprocess.run(args, capture_output=True, text=True, check=True,
                             env=os.environ.copy())
    summary = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert summary['episodes_run_this_process'] == total - done_before
    # Same result as a run that was never interrupted.
    ref = tmp_path / 'ref'
    assert main([*_tune_args(ref, '--no-plots')]) == 0
    hist_killed = json.loads((out / 'history.json').read_text())['iterations']
    hist_ref = json.loads((ref / 'history.json').read_text())['iterations']
    assert hist_killed == hist_ref


def test_engine_several_scenarios_shape_and_mean() -> None:
    a = Scenario()
    b = load_scenario('case2')
    cand = _candidates(2, 3)
    with EvaluationEngine([a, b], [7, 8], runner=surrogate_runner, workers=1) as eng:
        per = eng.evaluate_episodes(cand)
        assert per.shape == (3, 2, 2)
        np.testing.assert_allclose(eng.evaluate_batch(cand), per.reshape(3, -1).mean(axis=1))
        assert not np.array_equal(per[:, 0], per[:, 1])     # 15 deg start costs more than 8


@pytest.mark.parametrize('eta', [(1e-2, 1e-4, 1e-5), (6.5487605743239094e-3, 3e-7, 1e-3)])
def test_params_file_reads_back_as_floats(tmp_path, eta):
    """1e-05 written as repr would read back as the string '1e-05' (YAML 1.1): it must not."""
    import yaml
    from balancebot_tuner.tune import write_params_file

    path = tmp_path / 'best_eta.yaml'
    write_params_file(path, eta, header=['test'])
    data = yaml.safe_load(path.read_text())
    for node in ('tilt_dflc', 'wheel_dflc'):
        values = list(data[node]['ros__parameters'].values())
        assert all(type(v) is float for v in values), values
        assert values == list(eta)
