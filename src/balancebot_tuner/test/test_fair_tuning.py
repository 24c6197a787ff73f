"""Fair tuning (balancebot_tuner.fair): small-budget reproduction, fairness invariants, defaults.

The small-budget reference (test/data/fair_small_reference.yaml) was produced by the documented
command with the budget of :data:`SMALL` (regenerate after a deliberate change of the plant,
estimator or classical controllers with ``python -m balancebot_tuner.fair`` + SMALL and copy
the ``values`` / ``j_train`` of its defaults.yaml). The run is deterministic (seeded MJaya,
seeded episodes), so the values must match exactly, not approximately.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from balancebot_tuner import fair

REFERENCE = Path(__file__).parent / 'data' / 'fair_small_reference.yaml'
SMALL = ['--controllers', 'lqr', 'pid', '--population', '4', '--iterations', '2', '--seeds', '1',
         '--draws', '1', '--eval-seeds', '1', '--eval-draws', '1', '--workers', '1', '--quiet']


@pytest.fixture(scope='module')
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('fair')
    assert fair.main([*SMALL, '--out', str(out / 'run'),
                      '--write-defaults', str(out / 'merged.yaml')]) == 0
    return out


def test_small_budget_reproduces_the_committed_reference(small_run):
    ref = yaml.safe_load(REFERENCE.read_text())
    assert ref['args'] == SMALL
    got = yaml.safe_load((small_run / 'run' / 'defaults.yaml').read_text())
    assert set(got['controllers']) == set(ref['controllers'])
    for name, sec in ref['controllers'].items():
        assert got['controllers'][name]['values'] == sec['values'], name
        assert got['controllers'][name]['j_train'] == sec['j_train'], name


def test_fairness_invariants_from_the_run_output(small_run):
    res = json.loads((small_run / 'run' / 'results.json').read_text())
    proto = res['protocol']
    assert res['fairness_problems'] == []
    assert fair.check_fairness(res) == []
    digest = fair.protocol_digest(proto)
    assert {sec['protocol_digest'] for sec in res['controllers'].values()} == {digest}
    budget = proto['mjaya']['population'] * proto['mjaya']['iterations']
    assert budget == 4 * 2 == proto['mjaya']['evaluations_per_controller']
    for name, sec in res['controllers'].items():
        assert sec['evaluations'] == budget, name
        assert len(sec['history']) == proto['mjaya']['iterations'], name
        assert set(sec['evaluation']['tuned']) == {'nominal/case1', 'nominal/case2',
                                                   'draws/case1', 'draws/case2', 'draws/all'}
        for block in sec['evaluation']['tuned'].values():
            assert {'tilt_rmse_deg', 'x_rms_m', 'effort_nms', 'fall_rate', 'j'} <= set(block)
    train, ev = proto['training'], proto['evaluation']
    assert train['episodes_per_candidate'] == 2 * 1 * (1 + 1)   # scenarios x seeds x plants
    assert not set(train['seeds']) & set(range(100, 108))
    assert ev['seeds'] == [100]
    assert train['family_seed'] != ev['family_seed']
    # the merged defaults file keeps the protocol and passes the same check
    merged = yaml.safe_load((small_run / 'merged.yaml').read_text())
    assert merged['protocol'] == proto
    assert fair.check_fairness(merged) == []


def test_merge_refuses_sections_tuned_under_another_protocol(small_run, tmp_path):
    doc = yaml.safe_load((small_run / 'run' / 'defaults.yaml').read_text())
    target = tmp_path / 'defaults.yaml'
    fair.merge_defaults(target, {'protocol': doc['protocol'],
                                 'controllers': {'lqr': doc['controllers']['lqr']}})
    other = json.loads(json.dumps(doc['protocol']))
    other['mjaya']['iterations'] += 1
    with pytest.raises(fair.FairError, match='another protocol'):
        fair.merge_defaults(target, {'protocol': other,
                                     'controllers': {'pid': doc['controllers']['pid']}})
    merged = fair.merge_defaults(target, {'protocol': doc['protocol'],
                                          'controllers': {'pid': doc['controllers']['pid']}})
    assert set(merged['controllers']) == {'lqr', 'pid'}


def test_check_fairness_reports_overlapping_seeds_and_draws():
    proto = {'training': {'seeds': [100, 2000], 'family_seed': 1000, 'draws': 2},
             'evaluation': {'seeds': [100, 101], 'family_seed': 1000, 'draws': 4}}
    problems = fair.check_fairness({'protocol': proto, 'controllers': {
        'lqr': {'protocol_digest': 'other'}}})
    assert any('overlap' in p for p in problems)
    assert any('same family seed' in p for p in problems)
    assert any('another protocol' in p for p in problems)


def test_episode_sets_cross_and_cycle():
    train = fair.EpisodeSet(('case1', 'case2'), (7, 8), 5, 2, True, cross=True)
    cells = train.cells()
    assert len(cells) == 2 * 3 * 2
    assert {(s, d) for s, d, _ in cells} == {(s, d) for s in (0, 1) for d in (None, 0, 1)}
    ev = fair.EpisodeSet(('case1',), (100, 101), 9, 3, False, cross=False)
    assert ev.cells() == [(0, 0, 100), (0, 1, 101), (0, 2, 100)]


def test_search_space_options():
    assert fair.SPACES['lqr'].options([1, 2, 3, 4, 5]) == {'q': [1.0, 2.0, 3.0, 4.0], 'r': 5.0}
    assert fair.SPACES['mjaya-dflc'].options([1e-3, 2e-3, 3e-4]) == {
        'eta_w': 1e-3, 'eta_c': 2e-3, 'eta_sigma': 3e-4}
    assert fair.SPACES['lqr'].lipschitz() < 1e-6      # the eta step cap is not applied to Q, R


def test_cli_rejects_bad_budget(tmp_path, capsys):
    assert fair.main(['--seeds', '0', '--out', str(tmp_path)]) == 2
    assert '--seeds must be >= 1' in capsys.readouterr().err


def test_shipped_defaults_file_is_one_fair_run():
    from balancebot_control.lqr import FAIR_DEFAULTS_FILE

    shipped = yaml.safe_load(FAIR_DEFAULTS_FILE.read_text())
    assert fair.check_fairness(shipped) == []
    assert {'lqr', 'pid'} <= set(shipped['controllers'])
    proto = shipped['protocol']
    assert not set(proto['training']['seeds']) & set(proto['evaluation']['seeds'])
    for name, sec in shipped['controllers'].items():
        assert sec['command'].startswith('python -m balancebot_tuner.fair '), name
        assert len(sec['git_commit']) == 40, name
        space = fair.SPACES[name]
        assert sec['space']['names'] == list(space.names), name
        assert all(lo <= sec['values'][k] <= hi for k, lo, hi in zip(
            space.names, space.lower, space.upper, strict=True)), name


def test_shipped_defaults_file_is_one_fair_run_and_matches_tuned_eta():
    from balancebot_control.learning import TUNED_ETA_FILE, load_eta
    from balancebot_control.lqr import FAIR_DEFAULTS_FILE

    shipped = yaml.safe_load(FAIR_DEFAULTS_FILE.read_text())
    assert fair.check_fairness(shipped) == []
    assert {'lqr', 'pid', 'mjaya-dflc'} <= set(shipped['controllers'])
    proto = shipped['protocol']
    assert not set(proto['training']['seeds']) & set(proto['evaluation']['seeds'])
    for sec in shipped['controllers'].values():
        assert sec['command'].startswith('python -m balancebot_tuner.fair ')
        assert len(sec['git_commit']) == 40
    eta = shipped['controllers']['mjaya-dflc']['values']
    assert load_eta(TUNED_ETA_FILE, 'tilt') == eta          # what the writer wrote, exactly
    assert load_eta(TUNED_ETA_FILE, 'wheel')['eta_w'] == eta['eta_w']
