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
