"""compare CLI: report files, aggregates from real episodes, paper columns, figures."""

from __future__ import annotations

import json

import pytest
from balancebot_tuner.compare import PAPER, main


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp('cmp')
    rc = main(['--scenarios', 'case1', '--controllers', 'dflc', 'lqr', '--seeds', '2',
               '--duration', '2.5', '--workers', '1', '--out', str(out)])
    assert rc == 0
    return out


def test_writes_json_markdown_and_figures(report):
    data = json.loads((report / 'comparison.json').read_text())
    assert data['controllers'] == ['dflc', 'lqr']
    agg = data['aggregate']['case1']['dflc']
    assert agg['episodes'] == 2
    assert set(agg['tilt_rmse_deg']) == {'mean', 'std', 'worst', 'n'}
    assert len(data['episodes']['case1']['lqr']) == 2
    assert data['compute_us']['dflc'] > 0.0
    for fig in data['figures']:
        assert (report / fig).stat().st_size > 1000
    assert 'case1_dflc_learning.png' in data['figures']
    md = (report / 'comparison.md').read_text()
    assert f"[{PAPER['mjaya-dflc']['case1']['tilt_rmse_deg']:g}]" in md
    assert 'disagree' in md


def test_aggregate_matches_episode_rows(report):
    data = json.loads((report / 'comparison.json').read_text())
    rows = [m['tilt_rmse_deg'] for m in data['episodes']['case1']['lqr']]
    assert data['aggregate']['case1']['lqr']['tilt_rmse_deg']['mean'] == pytest.approx(
        sum(rows) / len(rows))
    assert data['aggregate']['case1']['lqr']['tilt_rmse_deg']['worst'] == max(rows)


def test_unknown_controller_is_rejected(tmp_path, capsys):
    assert main(['--controllers', 'nope', '--out', str(tmp_path)]) == 2
    assert 'unknown controller' in capsys.readouterr().err


def test_seed_start_runs_the_held_out_seeds(tmp_path):
    """--seed-start 100 --seeds 1: the one lqr row is the episode of seed 100, not of seed 0."""
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import run_episode
    from balancebot_tuner.metrics import episode_metrics

    rc = main(['--scenarios', 'case1', '--controllers', 'lqr', '--seeds', '1', '--seed-start',
               '100', '--duration', '1.5', '--workers', '1', '--no-pareto', '--out',
               str(tmp_path)])
    assert rc == 0
    data = json.loads((tmp_path / 'comparison.json').read_text())
    assert data['seed_start'] == 100
    [row] = data['episodes']['case1']['lqr']
    scenario = load_scenario('case1', {'duration_s': 1.5})
    want = {seed: episode_metrics(run_episode(scenario, 'lqr', seed=seed))['tilt_rmse_deg']
            for seed in (0, 100)}
    assert want[0] != want[100]
    assert row['tilt_rmse_deg'] == pytest.approx(want[100], abs=1e-12)
    assert 'Seeds 100..100 per scenario' in (tmp_path / 'comparison.md').read_text()


def test_negative_seed_start_is_rejected(tmp_path, capsys):
    assert main(['--controllers', 'lqr', '--seed-start', '-1', '--out', str(tmp_path)]) == 2
    assert 'seed-start' in capsys.readouterr().err
