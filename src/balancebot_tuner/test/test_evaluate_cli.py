"""evaluate CLI: JSON shape, table, error messages and exit codes; shared cli helpers."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from balancebot_tuner.evaluate import build_parser, main
from balancebot_tuner.metrics import METRIC_NAMES

from balancebot_control import registry
from balancebot_tuner import cli

SHORT = ['--set', 'duration_s=2.5']


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_shape(capsys):
    code, out, err = _run(capsys, '--controller', 'lqr', '--scenario', 'case1', '--seeds', '2',
                          '--json', *SHORT)
    assert code == 0, err
    data = json.loads(out)              # exactly one JSON object on stdout
    assert data['controller'] == 'lqr' and data['scenario'] == 'case1'
    assert data['seeds'] == 2 and data['seed_list'] == [0, 1]
    assert data['fell'] == 0 and data['fall_seeds'] == []
    for key in METRIC_NAMES:
        assert set(data[key]) == {'mean', 'std', 'worst', 'n'}, key
    assert data['tilt_rmse_deg']['n'] == 2
    assert data['tilt_rmse_deg']['worst'] >= data['tilt_rmse_deg']['mean'] > 0.0
    assert data['step_time_us'] > 0.0


def test_yaml_path_seed_start_and_options(capsys, tmp_path):
    path = tmp_path / 'mine.yaml'
    path.write_text('base: case2\nname: mine\nduration_s: 2.5\n')
    code, out, err = _run(capsys, '--controller', 'pid', '--scenario', str(path), '--seeds', '1',
                          '--seed-start', '5', '--option', 'kp_theta=18', '--json')
    assert code == 0, err
    data = json.loads(out)
    assert data['scenario'] == 'mine' and data['seed_list'] == [5]
    assert data['options'] == {'kp_theta': 18}


def test_table_output(capsys):
    code, out, _ = _run(capsys, '--controller', 'lqr', '--seeds', '1', *SHORT)
    assert code == 0
    assert 'tilt_rmse_deg' in out and 'controller lqr' in out and 'fell 0' in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


@pytest.mark.parametrize(('argv', 'match'), [
    (['--controller', 'nope'], "unknown controller 'nope'"),
    (['--controller', 'lqr', '--scenario', 'case9'], "unknown scenario 'case9'"),
    (['--controller', 'lqr', '--scenario', '/no/such.yaml'], "'/no/such.yaml' does not exist"),
    (['--controller', 'lqr', '--option', 'q=[1,2]'], 'lqr option q'),
    (['--controller', 'lqr', '--option', 'bogus=1'], "rejected the options \\['bogus'\\]"),
    (['--controller', 'lqr', '--option', 'noequals'], 'KEY=VALUE'),
    (['--controller', 'pid', '--option', 'kp_theta=-1'], 'kp_theta'),
    (['--controller', 'lqr', '--seeds', '0'], '--seeds'),
    (['--controller', 'lqr', '--band-deg', '0'], '--band-deg'),
    (['--controller', 'lqr', '--set', 'actuator.torque_limit_nm=-1'],
     'actuator.torque_limit_nm'),
    (['--controller', 'lqr', '--estimator', 'filter=madgwick'], 'filter'),
])
def test_errors_are_clear_and_exit_2(capsys, argv, match):
    extra = [] if '--seeds' in argv else ['--seeds', '1']
    code, out, err = _run(capsys, *argv, *extra)
    assert code == 2
    assert out == ''
    assert err.startswith('evaluate: error: ')
    assert re.search(match, err), err


def test_registered_but_missing_controller(capsys, monkeypatch):
    monkeypatch.setitem(registry.FACTORIES, 'ghost', 'balancebot_control.ghost:make_ghost')
    code, _, err = _run(capsys, '--controller', 'ghost', '--seeds', '1')
    assert code == 2
    assert "controller 'ghost' is registered but not available" in err


def test_every_registered_name_is_accepted_by_the_parser():
    parser = build_parser()
    for name in registry.controller_names():
        assert parser.parse_args(['--controller', name]).controller == name


def test_module_entry_point():
    proc = subprocess.run(
        [sys.executable, '-m', 'balancebot_tuner.evaluate', '--controller', 'lqr', '--scenario',
         'case2', '--seeds', '1', '--json', *SHORT],
        capture_output=True, text=True, check=False, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)['scenario'] == 'case2'
    bad = subprocess.run([sys.executable, '-m', 'balancebot_tuner.evaluate', '--controller',
                          'nope'], capture_output=True, text=True, check=False, timeout=120)
    assert bad.returncode == 2 and 'unknown controller' in bad.stderr


def test_cli_helpers():
    assert cli.parse_options(['a=1', 'b=[1, 2]', 'c=false', 'd=x y', 'e=']) == {
        'a': 1, 'b': [1, 2], 'c': False, 'd': 'x y', 'e': ''}
    with pytest.raises(cli.CliError, match='KEY=VALUE'):
        cli.parse_options(['=3'])
    assert cli.seed_list(3, None, 4) == [4, 5, 6]
    assert cli.seed_list(2, 0, 4) == [0, 1]
    assert cli.dump_json({'a': float('nan'), 'b': np.float64(2.0)}) == \
        '{"a": null, "b": 2.0}'
    table = cli.format_table(['m', 'v'], [['x', 1.23456], ['yy', None]])
    assert table.splitlines()[2].startswith('x ') and table.splitlines()[3].endswith('-')
