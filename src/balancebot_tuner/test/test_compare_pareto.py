"""compare Pareto view: dominance against the LQR weight sweep, real-episode front, figure."""

from __future__ import annotations

import pytest
from balancebot_tuner.plots import PlotError, _front_2d, plot_pareto

from balancebot_tuner import compare


def _p(rmse, xrms, effort, falls=0):
    return {'tilt_rmse_deg': rmse, 'x_rms_m': xrms, 'effort_integral_nms': effort, 'falls': falls}


def test_dominance_needs_every_axis_no_worse_and_no_fall():
    ctl = _p(2.0, 0.2, 1.0)
    assert compare.dominates(_p(1.9, 0.2, 1.0), ctl)
    assert not compare.dominates(_p(1.9, 0.21, 1.0), ctl)        # more drift
    assert not compare.dominates(_p(1.9, 0.1, 1.1), ctl)         # more effort
    assert not compare.dominates(_p(2.0, 0.2, 1.0), ctl)         # equal is not better
    assert not compare.dominates(_p(1.0, 0.1, 0.5, falls=1), ctl)


def test_pareto_summary_picks_the_lowest_rmse_dominating_weighting():
    front = [{**_p(1.8, 0.1, 0.9), 'q': [1, 1, 1, 1], 'r': 1.0},
             {**_p(1.5, 0.15, 0.8), 'q': [2, 1, 1, 1], 'r': 1.0},
             {**_p(1.0, 0.5, 0.5), 'q': [3, 1, 1, 1], 'r': 1.0}]
    out = compare.pareto_summary(front, {'a': _p(2.0, 0.2, 1.0), 'b': _p(0.5, 0.01, 0.1)})
    assert out['a']['dominated_by'] == 2
    assert out['a']['best']['q'] == [2, 1, 1, 1]
    assert out['a']['rmse_excess'] == pytest.approx(2.0 / 1.5 - 1.0)
    assert out['b'] == {'dominated_by': 0, 'best': None, 'rmse_excess': None}


def test_front_2d_keeps_non_dominated_points():
    assert _front_2d([(1.0, 3.0), (2.0, 2.0), (3.0, 2.5), (4.0, 1.0)]) == [
        (1.0, 3.0), (2.0, 2.0), (4.0, 1.0)]


def test_run_pareto_sweeps_the_grid_on_real_episodes(tmp_path):
    per_episode = {'case1': {'x': [{'tilt_rmse_deg': 3.0, 'x_rms_m': 0.1,
                                    'effort_integral_nms': 1.0, 'fell': False}]}}
    out = compare.run_pareto(['case1'], 1, 1.0, per_episode, engine='batch', executor=None,
                             workers=1)
    front = out['case1']['front']
    assert len(front) == len(compare.pareto_weights())
    assert len({(tuple(f['q']), f['r']) for f in front}) == len(front)
    assert all(f['tilt_rmse_deg'] > 0.0 for f in front if not f['falls'])
    assert out['case1']['points']['x']['tilt_rmse_deg'] == 3.0
    path = plot_pareto(front, out['case1']['points'], tmp_path / 'p.png', 'test')
    assert path.stat().st_size > 1000
    with pytest.raises(PlotError):
        plot_pareto(front, {}, tmp_path / 'q.png')
