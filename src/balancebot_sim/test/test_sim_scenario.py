"""Scenario YAML: built-ins, partial merge, overrides, round trip, errors naming the key."""

from __future__ import annotations

import math

import pytest
import yaml
from balancebot_sim.scenario import (
    PAPER_IMPULSE,
    Scenario,
    ScenarioError,
    apply_overrides,
    dump_scenario,
    load_scenario,
    scenario_from_dict,
    scenario_names,
    scenario_to_dict,
)
from hypothesis import example, given, settings
from hypothesis import strategies as st

ISSUE_EXAMPLE = """
name: case1
duration_s: 10.0
sample_time_s: 0.01
initial_state: {x_m: 0.0, x_dot_mps: 0.0, theta_deg: 8.0, theta_dot_dps: 0.0}
plant: {body_mass_kg: 0.52, chassis_mass_kg: 1.80, com_distance_m: 0.25, wheel_radius_m: 0.04,
        wheel_mass_kg: 0.10, wheel_base_m: 0.14, gravity_mps2: 9.80}
actuator: {torque_limit_nm: 2.0, dead_zone_nm: 0.0}
noise: {process_std: 0.05, sensor_std: 0.03}
disturbances: [{t_s: 2.0, duration_s: 0.02, torque_nm: 3.0}]
seed: 0
"""


def _write(tmp_path, text, name='s.yaml'):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def test_builtins():
    assert scenario_names() == ['case1', 'case1-encoderless', 'case2', 'drive', 'experiment']
    case1 = load_scenario('case1')
    assert case1 == Scenario()
    assert case1.steps == 1000
    assert case1.disturbances == (PAPER_IMPULSE,)
    case2 = load_scenario('case2')
    assert case2.initial_state.theta_deg == 15.0
    assert case2.disturbances == case1.disturbances
    exp = load_scenario('experiment')
    assert exp.duration_s == 20.0
    kinds = [d.kind for d in exp.disturbances]
    assert kinds == ['fan', 'pulse']
    assert exp.disturbances[0].duration_s == math.inf
    assert exp.disturbances[1].t_s == 12.0
    assert exp.disturbances[1].force_n > 0.0


def test_issue_example_keys_are_accepted(tmp_path):
    assert load_scenario(_write(tmp_path, ISSUE_EXAMPLE)) == Scenario()


def test_partial_file_merges_over_defaults(tmp_path):
    s = load_scenario(_write(tmp_path, 'initial_state: {theta_deg: 12}\nnoise: {sensor_std: 0}\n'))
    assert s.initial_state.theta_deg == 12.0
    assert isinstance(s.initial_state.theta_deg, float)
    assert s.initial_state.x_m == 0.0
    assert s.noise.sensor_std == 0.0
    assert s.noise.process_std == 0.05
    assert s.plant == Scenario().plant
    assert s.disturbances == Scenario().disturbances
    empty = load_scenario(_write(tmp_path, '', 'empty.yaml'))
    assert empty == Scenario()


def test_base_key_merges_over_another_scenario(tmp_path):
    s = load_scenario(_write(tmp_path, 'base: case2\nseed: 4\n'))
    assert s == load_scenario('case2', {'seed': 4})


@pytest.mark.parametrize('name', ['case1', 'case2', 'experiment'])
def test_round_trip(tmp_path, name):
    s = load_scenario(name, {'seed': 11, 'sensors.gyro_bias_dps': 0.5})
    assert scenario_from_dict(scenario_to_dict(s)) == s
    dump_scenario(s, tmp_path / 'out.yaml')
    assert load_scenario(tmp_path / 'out.yaml') == s
    assert yaml.safe_load((tmp_path / 'out.yaml').read_text())['name'] == name


def test_dotted_overrides():
    s = load_scenario('case1', {'seed': 3, 'initial_state.theta_deg': 12,
                                'disturbances.0.torque_nm': -1.5,
                                'actuator': {'dead_zone_nm': 0.1}})
    assert s.seed == 3
    assert s.initial_state.theta_deg == 12.0
    assert s.disturbances[0].torque_nm == -1.5
    assert s.actuator.dead_zone_nm == 0.1
    assert s.actuator.torque_limit_nm == 2.0
    assert apply_overrides(s, {'disturbances': []}).disturbances == ()
    assert apply_overrides(s, None) is s


@pytest.mark.parametrize(('text', 'key'), [
    ('foo: 1\n', 'foo'),
    ('initial_state: {theta_deg: abc}\n', r'initial_state\.theta_deg'),
    ('initial_state: {theta_deg: 95}\n', r'initial_state\.theta_deg'),
    ('initial_state: {theta: 5}\n', r'initial_state\.theta'),
    ('initial_state: 5\n', 'initial_state'),
    ('plant: {body_mass_kg: -1}\n', r'plant\.body_mass_kg'),
    ('plant: {wheel_radius_m: .nan}\n', r'plant\.wheel_radius_m'),
    ('plant: {wheel_inertia_kgm2: -1.0}\n', r'plant\.wheel_inertia_kgm2'),
    ('actuator: {torque_limit_nm: 0}\n', r'actuator\.torque_limit_nm'),
    ('actuator: {dead_zone_nm: 2.5}\n', r'actuator\.dead_zone_nm'),
    ('actuator: {motor_model: 1}\n', r'actuator\.motor_model'),
    ('actuator: {driver_drop_v: 13}\n', r'actuator\.driver_drop_v'),
    ('noise: {process_std: -0.1}\n', r'noise\.process_std'),
    ('sensors: {accel_range_g: 3}\n', r'sensors\.accel_range_g'),
    ('sensors: {encoder_counts_per_rev: 12.5}\n', r'sensors\.encoder_counts_per_rev'),
    ('sensors: {gyro_bias_dps: 600}\n', r'sensors\.gyro_bias_dps'),
    ('disturbances: [{t_s: 1, duration_s: 0.1}, {kind: wind, t_s: 1, duration_s: 1}]\n',
     r'disturbances\.1\.kind'),
    ('disturbances: [{duration_s: 0.1}]\n', r'disturbances\.0\.t_s'),
    ('disturbances: [{t_s: 1, duration_s: 0}]\n', r'disturbances\.0\.duration_s'),
    ('disturbances: {t_s: 1}\n', 'disturbances'),
    ('seed: true\n', 'seed'),
    ('seed: -1\n', 'seed'),
    ('seed: 1.5\n', 'seed'),
    ('sample_time_s: 0\n', 'sample_time_s'),
    ('duration_s: 0.001\n', 'duration_s'),
    ('duration_s: .inf\n', 'duration_s'),
    ('fall_limit_deg: 120\n', 'fall_limit_deg'),
    ('rk4_substeps: 0\n', 'rk4_substeps'),
    ('name: ""\n', 'name'),
    ('base: 3\n', 'base'),
])
def test_errors_name_the_key(tmp_path, text, key):
    with pytest.raises(ScenarioError, match=f'scenario key {key}[: ]'):
        load_scenario(_write(tmp_path, text))


def test_other_errors(tmp_path):
    with pytest.raises(ScenarioError, match="'no_such_case'"):
        load_scenario('no_such_case')
    with pytest.raises(ScenarioError, match='top level'):
        load_scenario(_write(tmp_path, '- 1\n- 2\n'))
    with pytest.raises(ScenarioError, match='invalid YAML'):
        load_scenario(_write(tmp_path, 'a: [1, 2\n'))
    with pytest.raises(ScenarioError, match=r'scenario key plant\.foo'):
        load_scenario('case1', {'plant.foo': 1.0})
    with pytest.raises(ScenarioError, match=r'scenario key disturbances\.3'):
        load_scenario('case1', {'disturbances.3.t_s': 1.0})
    with pytest.raises(ScenarioError, match=r'scenario key initial_state\.theta_deg'):
        load_scenario('case1', {'initial_state.theta_deg': '12'})


def _leaf_keys(data, prefix=''):
    for k, v in data.items():
        if isinstance(v, dict):
            yield from _leaf_keys(v, f'{prefix}{k}.')
        elif isinstance(v, list):
            for i, item in enumerate(v):
                yield from _leaf_keys(item, f'{prefix}{k}.{i}.')
        else:
            yield prefix + k


LEAF_KEYS = sorted(_leaf_keys(scenario_to_dict(load_scenario('experiment'))))
ANY_VALUE = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                      st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                      st.lists(st.integers(), max_size=2),
                      st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=300, deadline=None)
@example(key='actuator.torque_limit_nm', value=0.01)
@given(key=st.sampled_from(LEAF_KEYS), value=ANY_VALUE)
def test_any_value_either_loads_or_names_the_key(key, value):
    """Fuzz: a bad value never escapes as another exception, and the message names the key."""
    try:
        s = load_scenario('experiment', {key: value})
    except ScenarioError as exc:
        assert key in str(exc)  # cross-field checks name both keys
    else:
        assert scenario_from_dict(scenario_to_dict(s)) == s
