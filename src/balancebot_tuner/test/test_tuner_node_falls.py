"""Tuner node through the real graph: episodes that fall score exactly like the offline objective.

Own module (own graph, started with a scenario file released from 40 deg): a second graph must
not share the domain with the module-scoped graph of test_tuner_node_graph.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy  # noqa: F401  (a hard requirement: a missing rclpy fails, never skips)
from balancebot_tuner.objective import ObjectiveWeights


def _sibling():
    """The graph helpers of test_tuner_node_graph.py (pytest runs with --import-mode=importlib)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).with_name('test_tuner_node_graph.py')
    spec = importlib.util.spec_from_file_location('_tuner_node_graph_helpers', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_g = _sibling()
DURATION_S, SEED, _call, _wait_state, running_graph = (
    _g.DURATION_S, _g.SEED, _g._call, _g._wait_state, _g.running_graph)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_falls_and_applied_effort_score_like_the_offline_objective(tmp_path):
    """Released from 40 deg at 300 deg/s candidates fall: fall rows, penalty, applied torque match.

    (With the robust prior the DFLC recovers from 44 deg at rest and from 400 deg/s upright,
    and from 35 deg at 200 deg/s, the release this test used before; docs/robustness.md.)
    """
    import yaml
    from balancebot_tuner.objective import episode_cost

    base = yaml.safe_load(load_scenario_path('case1').read_text())
    base['initial_state']['theta_deg'] = 40.0
    base['initial_state']['theta_dot_dps'] = 300.0
    scenario_file = tmp_path / 'fall40.yaml'
    scenario_file.write_text(yaml.safe_dump(base))
    # Plant autostart on: ~/tune usually arrives while that first episode runs; the tuner
    # waits for its end before resetting (else the branches would adapt during the resets).
    with running_graph(tmp_path / 'logs', scenario=str(scenario_file), autostart=True,
                       population=3, iterations=1, output_dir=str(tmp_path / 'out')) as g:
        _runner, _ctx, executor, probe, tuner = g
        assert _call(executor, probe, 'tune').success
        status = _wait_state(executor, tuner, ('finished', 'failed', 'cancelled'), 120.0)
        assert status['state'] == 'finished', status['message']
        assert tuner.wait(5.0)
        # eq (15) with the applied torque (plant/applied_torque) instead of the command.
        from rclpy.parameter import Parameter

        results = tuner.set_parameters([
            Parameter('weights.effort', value='applied'),
            Parameter('evaluate_default', value=False),
            Parameter('output_dir', value=str(tmp_path / 'applied'))])
        assert all(r.successful for r in results)
        assert _call(executor, probe, 'tune').success
        status = _wait_state(executor, tuner, ('finished', 'failed', 'cancelled'), 120.0)
        assert status['state'] == 'finished', status['message']
    applied = json.loads((tmp_path / 'applied' / 'history.json').read_text())['iterations'][0]
    weights = ObjectiveWeights(effort='applied')
    np.testing.assert_allclose(
        applied['costs'], [episode_cost(scenario_of(scenario_file), 'dflc', SEED, np.asarray(c),
                                        weights=weights) for c in applied['candidates']],
        rtol=1e-12, atol=0.0)
    hist = json.loads((tmp_path / 'out' / 'history.json').read_text())
    scenario = scenario_of(scenario_file)
    costs = hist['iterations'][0]['costs']
    offline = [episode_cost(scenario, 'dflc', SEED, np.asarray(c))
               for c in hist['iterations'][0]['candidates']]
    np.testing.assert_allclose(costs, offline, rtol=1e-12, atol=0.0)
    assert max(costs) > ObjectiveWeights().fall_offset        # the fall path is exercised
    assert hist['j_default'] == pytest.approx(episode_cost(scenario, 'dflc', SEED, None),
                                              rel=1e-12)


def load_scenario_path(name):
    """Path of a built-in scenario YAML."""
    from pathlib import Path

    import balancebot_sim

    return Path(balancebot_sim.__file__).parent / 'scenarios' / f'{name}.yaml'


def scenario_of(path):
    """The tuner's scenario: the file, shortened to DURATION_S."""
    from balancebot_sim.scenario import load_scenario

    return load_scenario(str(path), {'duration_s': DURATION_S})
