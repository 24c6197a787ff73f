"""The graph description, its config files and the launch files (no running ROS needed)."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest
from balancebot_bringup.graph import (
    CONTROLLERS,
    GraphConfig,
    GraphError,
    build_graph,
    config_from_launch_values,
    config_from_settings,
    launch_node_kwargs,
    load_package_parameters,
    resolve_controller,
    tuner_graph_config,
)

LAUNCH_DIR = Path(__file__).resolve().parents[1] / 'launch'


@pytest.mark.parametrize('controller', CONTROLLERS)
def test_graph_nodes_per_controller(controller):
    specs = build_graph(GraphConfig(controller=controller))
    names = [s.name for s in specs]
    assert names[:2] == ['plant', 'imu_filter']
    if controller in ('lqr', 'pid'):
        assert names[2:] == ['classical']
        assert specs[2].parameters['controller'] == controller
    else:
        assert names[2:] == ['tilt_dflc', 'wheel_dflc', 'fusion']
        tilt, wheel = specs[2], specs[3]
        assert (tilt.parameters['branch'], wheel.parameters['branch']) == ('tilt', 'wheel')
        assert tilt.parameters['learner'] == ('dflc' if controller == 'mjaya-dflc'
                                              else controller)
    for spec in specs:
        assert spec.node_class().__name__.endswith('Node')


def test_graph_parameters_come_from_the_package_yaml_with_graph_overrides():
    control = load_package_parameters('balancebot_control')
    assert control['imu_filter']['q_angle'] == 0.001
    specs = {s.name: s for s in build_graph(GraphConfig(controller='dflc', scenario='case2',
                                                        seed=7, mode='realtime'))}
    assert specs['plant'].parameters['mode'] == 'realtime'
    assert specs['plant'].parameters['scenario'] == 'case2'
    assert specs['plant'].parameters['seed'] == 7
    assert specs['tilt_dflc'].parameters['seed'] == 7
    assert specs['imu_filter'].parameters['q_angle'] == 0.001
    assert specs['imu_filter'].parameters['sample_grid_s'] == 0.01
    assert specs['fusion'].parameters['stale_timeout_s'] == 0.05  # bringup.yaml realtime


def test_serial_source_swaps_the_plant_for_the_bridge():
    specs = build_graph(GraphConfig(source='serial', mode='realtime', controller='lqr',
                                    port='/dev/ttyUSB3'))
    assert specs[0].name == 'serial_bridge'
    assert (specs[0].package, specs[0].executable) == ('balancebot_bridge', 'serial_bridge')
    assert specs[0].parameters['port'] == '/dev/ttyUSB3'
    assert all(s.name != 'plant' for s in specs)
    imu = next(s for s in specs if s.name == 'imu_filter')
    assert imu.parameters['sample_grid_s'] == 0.0  # hardware stamps are used as they are


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'source': 'usb'}, 'graph source'),
    ({'mode': 'fast'}, 'graph mode'),
    ({'controller': 'mpc'}, 'graph controller'),
    ({'source': 'serial', 'mode': 'lockstep'}, 'real time only'),
    ({'seed': -5}, 'graph seed'),
])
def test_graph_config_errors_name_the_setting(kwargs, match):
    with pytest.raises(GraphError, match=match):
        GraphConfig(**kwargs).check()


def test_extra_nodes_join_the_graph_and_names_stay_unique():
    from balancebot_bringup.graph import NodeSpec

    tuner = NodeSpec('tuner', 'balancebot_tuner', 'tuner', 'balancebot_tuner.node:TunerNode')
    specs = build_graph(GraphConfig(controller='dflc'), extra_nodes=[tuner])
    assert specs[-1].name == 'tuner'
    with pytest.raises(GraphError, match='unique'):
        build_graph(GraphConfig(controller='dflc'),
                    extra_nodes=[NodeSpec('fusion', 'x', 'y', 'm:C')])


def test_mjaya_without_tuned_rates_says_what_runs(monkeypatch, tmp_path):
    from balancebot_control import learning

    monkeypatch.setattr(learning, 'TUNED_ETA_FILE', tmp_path / 'absent.yaml')
    name, options, note = resolve_controller('mjaya-dflc')
    assert (name, options['learner'], options['eta_file']) == ('mjaya-dflc', 'dflc', '')
    assert 'default learning rates' in note
    tuned = tmp_path / 'tuned.yaml'
    tuned.write_text('x: 1\n')
    monkeypatch.setattr(learning, 'TUNED_ETA_FILE', tuned)
    assert resolve_controller('mjaya-dflc') == ('mjaya-dflc',
                                                {'learner': 'dflc', 'eta_file': str(tuned)}, '')


def test_settings_and_launch_values():
    assert config_from_settings().controller == 'mjaya-dflc'
    cfg = config_from_launch_values({'controller': 'lqr', 'seed': '4', 'mode': ''})
    assert (cfg.controller, cfg.seed, cfg.mode) == ('lqr', 4, 'lockstep')
    with pytest.raises(GraphError, match='seed'):
        config_from_launch_values({'seed': 'x'})


class _Recorder:
    """Stands in for a launch action class: remembers its keyword arguments."""

    def __init__(self, *args, **kwargs):
        self.args = args
        self.kwargs = kwargs


def _fake_launch(monkeypatch, values):
    launch = types.ModuleType('launch')
    launch.LaunchDescription = list
    actions = types.ModuleType('launch.actions')
    actions.DeclareLaunchArgument = type('DeclareLaunchArgument', (_Recorder,), {})
    actions.ExecuteProcess = type('ExecuteProcess', (_Recorder,), {})
    actions.OpaqueFunction = type('OpaqueFunction', (_Recorder,), {})
    subs = types.ModuleType('launch.substitutions')

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return values.get(self.name, '')

    subs.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')
    ros_actions.Node = type('Node', (_Recorder,), {})
    for name, mod in {'launch': launch, 'launch.actions': actions,
                      'launch.substitutions': subs, 'launch_ros': launch_ros,
                      'launch_ros.actions': ros_actions}.items():
        monkeypatch.setitem(sys.modules, name, mod)


def _load_launch(path):
    spec = importlib.util.spec_from_file_location(path.stem.replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(('filename', 'values', 'config'), [
    ('balancebot.launch.py', {'controller': 'dflc', 'scenario': 'case2'},
     GraphConfig(controller='dflc', scenario='case2')),
    ('balancebot.launch.py', {'controller': 'lqr', 'mode': 'realtime'},
     GraphConfig(controller='lqr', mode='realtime')),
    ('robot.launch.py', {'controller': 'lqr', 'port': '/dev/ttyACM1'},
     GraphConfig(controller='lqr', source='serial', mode='realtime', port='/dev/ttyACM1')),
])
def test_launch_files_build_the_same_graph_as_the_description(monkeypatch, filename, values,
                                                              config):
    _fake_launch(monkeypatch, values)
    module = _load_launch(LAUNCH_DIR / filename)
    description = module.generate_launch_description()
    opaque = description[-1]
    nodes = opaque.kwargs['function'](None)
    expected = [launch_node_kwargs(s) for s in build_graph(config)]
    assert [n.kwargs for n in nodes if type(n).__name__ == 'Node'] == expected


def test_launch_record_argument_adds_ros2_bag_record(monkeypatch):
    _fake_launch(monkeypatch, {'controller': 'lqr', 'record': '/tmp/bag'})
    module = _load_launch(LAUNCH_DIR / 'balancebot.launch.py')
    actions = module.generate_launch_description()[-1].kwargs['function'](None)
    rec = [a for a in actions if type(a).__name__ == 'ExecuteProcess']
    assert len(rec) == 1
    cmd = rec[0].kwargs['cmd']
    assert cmd[:6] == ['ros2', 'bag', 'record', '-s', 'mcap', '-o']
    assert '/wheel_torque_cmd' in cmd


@pytest.mark.parametrize('tuner', ['true', 'false', ''])
def test_launch_tuner_argument_appends_the_tuner_node(monkeypatch, tuner):
    from balancebot_bringup.tune_service import tuner_spec

    _fake_launch(monkeypatch, {'controller': 'dflc', 'seed': '3', 'tuner': tuner})
    module = _load_launch(LAUNCH_DIR / 'balancebot.launch.py')
    nodes = [a for a in module.generate_launch_description()[-1].kwargs['function'](None)
             if type(a).__name__ == 'Node']
    names = [n.kwargs['name'] for n in nodes]
    if tuner != 'true':
        assert 'tuner' not in names
        plant = nodes[names.index('plant')].kwargs['parameters'][0]
        assert plant['autostart'] is True
        return
    assert names[-1] == 'tuner'
    config = GraphConfig(controller='dflc', seed=3)
    expected = tuner_spec(scenario='case1', seeds=[3])
    assert nodes[-1].kwargs == launch_node_kwargs(expected)
    assert nodes[-1].kwargs['parameters'][0]['seeds'] == [3]
    plant = nodes[names.index('plant')].kwargs['parameters'][0]
    assert plant['autostart'] is False
    assert [n.kwargs for n in nodes[:-1]] == [
        launch_node_kwargs(s) for s in build_graph(tuner_graph_config(config))]


@pytest.mark.parametrize(('config', 'match'), [
    (GraphConfig(controller='lqr'), "controller 'lqr'"),
    (GraphConfig(controller='dflc', mode='realtime'), "mode 'realtime'"),
])
def test_tuner_graph_config_rejects_graphs_the_tuner_cannot_drive(config, match):
    with pytest.raises(GraphError, match=match):
        tuner_graph_config(config)


def test_rt_priority_puts_only_the_main_thread_of_a_node_on_sched_fifo(tmp_path):
    """The runner's prefix: the process on SCHED_FIFO, the threads it starts (DDS, BLAS) not."""
    import os
    import subprocess
    import sys

    from balancebot_bringup.runners import MultiProcessRunner

    specs = build_graph(GraphConfig(controller='lqr', mode='realtime'))
    prefix = MultiProcessRunner(specs, log_dir=tmp_path, rt_priority=5).rt_prefix()
    probe = ('import os, threading\n'
             'seen = []\n'
             't = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))\n'
             't.start(); t.join()\n'
             'print(os.sched_getscheduler(0) & 0xFF, seen[0])\n')
    run = subprocess.run([*prefix, sys.executable, '-c', probe], capture_output=True, text=True,
                         timeout=60, check=False)
    if run.returncode != 0 and 'chrt' in run.stderr:   # no CAP_SYS_NICE (CI=true: a failure)
        pytest.skip(f'chrt refused SCHED_FIFO here: {run.stderr.strip()}')
    main, thread = (int(v) for v in run.stdout.split())
    assert main == os.SCHED_FIFO
    assert thread == os.SCHED_OTHER


def test_rt_priority_runs_node_processes_under_chrt_and_only_in_realtime(tmp_path):
    import shutil

    from balancebot_bringup.runners import MultiProcessRunner, RunnerError, run_graph

    specs = build_graph(GraphConfig(controller='lqr', mode='realtime'))
    fifo = MultiProcessRunner(specs, log_dir=tmp_path, rt_priority=20)
    if shutil.which('chrt') is not None:
        assert fifo.command(specs[0])[:4] == [shutil.which('chrt'), '-f', '-R', '20']
    assert MultiProcessRunner(specs, log_dir=tmp_path).rt_prefix() == []
    for bad in (0, 100):
        with pytest.raises(RunnerError, match=rf'SCHED_FIFO priority 1\.\.99, got {bad}'):
            MultiProcessRunner(specs, log_dir=tmp_path, rt_priority=bad)
    for config, runner in ((GraphConfig(controller='lqr', mode='lockstep'), 'multi'),
                           (GraphConfig(controller='lqr', mode='realtime'), 'one')):
        with pytest.raises(RunnerError, match='multi-process realtime graph only'):
            run_graph(config, runner=runner, rt_priority=20)


def test_multiprocess_runner_passes_the_executor_to_every_node_process(tmp_path, monkeypatch):
    from balancebot_bringup.runners import MultiProcessRunner, RunnerError
    from balancebot_node_helpers.node_main import EXECUTOR_ENV

    specs = build_graph(GraphConfig(controller='lqr'))
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert MultiProcessRunner(specs, log_dir=tmp_path, executor='single').env[EXECUTOR_ENV] == (
        'single')
    assert EXECUTOR_ENV not in MultiProcessRunner(specs, log_dir=tmp_path).env   # default
    monkeypatch.setenv(EXECUTOR_ENV, 'fast')
    with pytest.raises(RunnerError, match=r"BALANCEBOT_EXECUTOR must be one of.*'fast'"):
        MultiProcessRunner(specs, log_dir=tmp_path)
