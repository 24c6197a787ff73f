"""Tuner node: settings validation, the resumable run loop (no graph), node parameters/services."""

from __future__ import annotations

import dataclasses
import json
import math
import sys

import numpy as np
import pytest
from balancebot_tuner.evaluation import surrogate_runner
from balancebot_tuner.graph_evaluation import (
    GraphCancelledError,
    TuneSettings,
    TuneSettingsError,
    run_tuning,
)


def test_graph_evaluation_core_imports_without_rclpy(monkeypatch):
    for name in [m for m in sys.modules if m.startswith('balancebot_tuner.graph_evaluation')]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, 'rclpy', None)
    import balancebot_tuner.graph_evaluation as ge

    assert ge.TuneSettings().check().population == 4


@pytest.mark.parametrize(('changes', 'match'), [
    ({'population': 2}, 'population must be an integer >= 3'),
    ({'iterations': 0}, 'iterations must be an integer >= 1'),
    ({'seeds': ()}, 'seeds: need at least one'),
    ({'seeds': (0, -1)}, r'seeds: every seed must be an integer >= 0, got -1'),
    ({'seeds': (3, 3)}, 'seeds: duplicate'),
    ({'eta_lower': (1e-2, 1e-4, 1e-5)}, r'bounds.eta_w: need finite 0 <= lower < upper'),
    ({'weights': {'q_x': -1.0}}, 'objective weight q_x must be finite and >= 0'),
    ({'weights': {'bogus': 1.0}}, r"weights: unknown key\(s\) \['bogus'\]"),
    ({'duration_s': -1.0}, 'duration_s must be in'),
    ({'service_timeout_s': 0.0}, 'service_timeout_s must be finite and > 0'),
    ({'scenario': 'no_such_scenario'}, "scenario 'no_such_scenario'"),
    ({'p_second_worst': 1.5}, r'p_second_worst must be in \[0, 1\]'),
])
def test_settings_errors_name_the_parameter(changes, match):
    with pytest.raises(TuneSettingsError, match=match):
        dataclasses.replace(TuneSettings(), **changes).check()


def _settings(tmp_path, **kw):
    base = dict(population=4, iterations=3, seeds=(1, 2), output_dir=str(tmp_path / 'run'),
                duration_s=1.0)
    base.update(kw)
    return TuneSettings(**base).check()


class _CancelAfter:
    """Surrogate runner that cancels (like ~/cancel) after ``n`` episodes."""

    def __init__(self, n):
        self.n = n
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.calls > self.n:
            raise GraphCancelledError('cancelled')
        return surrogate_runner(*args, **kwargs)


@pytest.mark.parametrize('cancel_after', [3, 13])
def test_cancelled_run_resumes_to_the_same_result(tmp_path, cancel_after):
    ref = run_tuning(_settings(tmp_path, output_dir=str(tmp_path / 'ref')), surrogate_runner)
    settings = _settings(tmp_path)
    with pytest.raises(GraphCancelledError):
        run_tuning(settings, _CancelAfter(cancel_after))
    statuses = []
    resumed = run_tuning(settings, surrogate_runner, publish=statuses.append)
    assert resumed['resumed'] == (cancel_after >= 2 * 5)  # a checkpoint exists after iteration 1
    assert resumed['j_best'] == ref['j_best']
    assert resumed['eta_best'] == ref['eta_best']
    # No finished episode is run twice: journaled ones come from the journal.
    total = (4 * 3 + 1) * 2
    assert resumed['episodes_run_this_process'] == total - cancel_after
    assert statuses[-1]['state'] == 'finished'
    hist = json.loads((tmp_path / 'run' / 'history.json').read_text())
    ref_hist = json.loads((tmp_path / 'ref' / 'history.json').read_text())
    assert hist['iterations'] == ref_hist['iterations']


def test_resume_with_other_settings_is_refused(tmp_path):
    run_tuning(_settings(tmp_path), surrogate_runner)
    from balancebot_tuner.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match='different settings'):
        run_tuning(_settings(tmp_path, optimizer_seed=5), surrogate_runner)
    fresh = run_tuning(_settings(tmp_path, optimizer_seed=5, fresh=True), surrogate_runner)
    assert not fresh['resumed']


def test_outputs_params_file_and_applied_eta(tmp_path):
    import yaml

    applied = []
    summary = run_tuning(_settings(tmp_path), surrogate_runner, apply_eta=applied.append)
    params = yaml.safe_load((tmp_path / 'run' / 'best_eta.yaml').read_text())
    for node in ('tilt_dflc', 'wheel_dflc'):
        assert params[node]['ros__parameters'] == summary['eta_best']
    assert applied == [summary['eta_best']]
    assert summary['evaluations'] == 12 and summary['episodes'] == 24
    assert math.isfinite(summary['j_default'])
    csv_rows = (tmp_path / 'run' / 'history.csv').read_text().strip().splitlines()
    assert len(csv_rows) == 1 + 12


@pytest.mark.parametrize('seed', [0, 7])
def test_offline_backend_matches_the_objective(tmp_path, seed):
    """run_tuning(runner=None) is the offline engine: its costs are episode_cost's."""
    from balancebot_tuner.objective import episode_cost

    settings = _settings(tmp_path, population=3, iterations=1, seeds=(seed,), duration_s=0.5,
                         evaluate_default=False)
    run_tuning(settings, None, controller='dflc')
    hist = json.loads((tmp_path / 'run' / 'history.json').read_text())
    scenario = settings.load_scenario()
    for cand, j in zip(hist['iterations'][0]['candidates'], hist['iterations'][0]['costs'],
                       strict=True):
        assert j == episode_cost(scenario, 'dflc', seed, np.asarray(cand))


# ------------------------------------------------------------------------------- node
def _node_test(fn):
    import rclpy
    from balancebot_bringup.testing import ros_context
    from balancebot_tuner.tuner_node import TunerNode

    with ros_context() as (ctx, executor):
        from rclpy.parameter import Parameter

        del rclpy
        node = TunerNode(context=ctx, parameter_overrides=[
            Parameter('service_timeout_s', value=0.3),
            Parameter('output_dir', value='/nonexistent-never-written')])
        executor.add_node(node)
        fn(node, ctx, executor)
        node._cancel.set()
        node.wait(10.0)


@pytest.mark.ros
def test_parameters_are_documented_and_validated():
    from rclpy.parameter import Parameter

    def check(node, ctx, executor):
        for name in node._table:
            desc = node.describe_parameter(name)
            assert desc.description, name
        for name, value, match in [
            ('population', 2, 'population'),
            ('seeds', [0, -3], 'seeds'),
            ('eta_upper', [0.01, 0.005], 'eta_upper needs 3 values'),
            ('weights.effort', 'torque', 'weights.effort must be one of'),
            ('scenario', 'no_such_scenario', 'no_such_scenario'),
        ]:
            old = node.get_parameter(name).value
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and match in result.reason, (name, result.reason)
            assert node.get_parameter(name).value == old
        ok = node.set_parameters([Parameter('population', value=6)])[0]
        assert ok.successful and node.get_parameter('population').value == 6

    _node_test(check)


@pytest.mark.ros
def test_tune_without_a_graph_fails_with_a_clear_status_and_cancel_is_refused_when_idle():
    from balancebot_bringup.testing import Probe, spin_until
    from std_srvs.srv import Trigger

    def check(node, ctx, executor):
        probe = Probe(ctx, 'tuner_probe')
        executor.add_node(probe.node)
        resp = probe.call(executor, Trigger, 'tuner/cancel', Trigger.Request())
        assert not resp.success and 'no tuning run' in resp.message
        resp = probe.call(executor, Trigger, 'tuner/tune', Trigger.Request())
        assert resp.success, resp.message
        assert spin_until(executor, lambda: node.status.get('state') == 'failed', 20.0)
        assert 'not available' in node.status['message']
        assert 'tilt_dflc' in node.status['message']

    _node_test(check)
