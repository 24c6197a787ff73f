"""The ONE description of the balancebot node graph, used by every runner and the launch files.

:func:`build_graph` turns a :class:`GraphConfig` (source sim|serial, mode lockstep|realtime,
controller, scenario, seed, serial port) into a list of :class:`NodeSpec`: package, executable,
node name, parameters (the packages' ``config/*.yaml`` merged with the graph's overrides),
remappings and the node class for the one-process runner. Consumers:

* :class:`balancebot_bringup.runners.OneProcessRunner` (all nodes in one executor),
* :class:`balancebot_bringup.runners.MultiProcessRunner` (one process per node, from install/),
* ``launch/*.launch.py`` (``launch_ros.actions.Node`` per spec, full ROS 2 installs).

Controllers: ``lqr``/``pid`` -> ``classical`` node; ``dflc``, ``dflc-literal``, ``t1fnn``,
``fcmac``, ``mjaya-dflc`` -> ``tilt_dflc`` + ``wheel_dflc`` + ``fusion`` (``mjaya-dflc`` = learner
dflc with the tuned learning rates file, or the default rates with a note when it is absent).
``extra_nodes`` appends nodes (e.g. a tuner node) to the same graph. No rclpy in here.

Watching (``describe``, ``live_view``; both off by default, so the default graph is unchanged):
``describe`` adds ``description_publisher`` (balancebot_description: the URDF on the latched
``robot_description``) and ``odometry`` (balancebot_control: estimated ``odom`` from the wheels
and the tilt, ``odom -> base_link`` on ``/tf`` where tf2_msgs exists); ``live_view`` adds both and
the ``live_view`` node (this package: the topics and the URDF over the Foxglove WebSocket on
127.0.0.1, port ``live_view_port``). They only listen to the control loop and publish nothing it
reads, so the episode is the same with or without them (lockstep: bit for bit).

Driving (issue #13, docs/driving.md): ``drive`` adds the ``drive`` node (balancebot_control:
``cmd_vel`` -> ``drive/reference`` + ``yaw_torque_cmd``); a scenario with a ``drive`` profile adds
it by itself, with ``play_scenario: true`` (the profile is played by sample time; override
``drive.play_scenario: false`` to drive such a scenario from ``cmd_vel``). The controllers follow
``drive/reference`` (in lockstep they wait for each sample's, ``drive_wait_s`` of the mode
settings, and the fusion pairs ``yaw_torque_cmd`` by stamp: deterministic); the yaw rate comes
from the encoders, or from the gyro for an encoder-less scenario. Without it the graph is
unchanged.

Source ``none`` is the controllers-only graph for bag replay: no plant, no bridge; imu_filter,
the controller nodes and fusion run with ``use_sim_time: true`` (a parameter override of the
parameter rclpy declares on every node, never declared by us), so the ``max_age_s`` check of
imu_filter measures a replayed sample's age against the replayed ``/clock`` (``play --clock`` or
``ros2 bag play --clock``): recorded stamps are fresh again (docs/ros-interface.md, "Bags").
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from balancebot_node_helpers.share import share_path

SOURCES = ('sim', 'serial', 'none')
MODES = ('lockstep', 'realtime')
FUZZY = ('dflc', 'dflc-literal', 'mjaya-dflc', 't1fnn', 'fcmac')
CLASSICAL = ('lqr', 'pid')
CONTROLLERS = FUZZY + CLASSICAL
#: Topics recorded by default (the plant-only ones are skipped for source=serial).
GRAPH_TOPICS = ('/clock', 'imu/data_raw', 'imu/data', 'joint_states', 'u_theta', 'u_x',
                'wheel_torque_cmd', 'plant/ground_truth', 'plant/applied_torque',
                'plant/episode_status')
#: Recorded as well when the graph drives.
DRIVE_TOPICS = ('cmd_vel', 'drive/reference', 'yaw_torque_cmd')


class GraphError(ValueError):
    """An invalid graph setting (the message names it)."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: how to start it in a process, in one process, or from launch."""

    name: str
    package: str
    executable: str
    factory: str
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: tuple[tuple[str, str], ...] = ()
    factory_kwargs: dict[str, Any] = field(default_factory=dict)

    def node_class(self) -> Any:
        """Import the node class named by ``factory`` (``module:Class``)."""
        module, cls = self.factory.split(':')
        return getattr(importlib.import_module(module), cls)


@dataclass(frozen=True)
class GraphConfig:
    """Graph-level settings (bringup.yaml ``graph`` section, CLI flags, make variables)."""

    source: str = 'sim'
    mode: str = 'lockstep'
    controller: str = 'mjaya-dflc'
    scenario: str = 'case1'
    seed: int = -1
    port: str = '/dev/ttyACM0'
    duration_s: float = 0.0
    initial_tilt_deg: float | None = None
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    describe: bool = False
    live_view: bool = False
    live_view_port: int = 8765
    drive: bool = False

    def check(self) -> GraphConfig:
        """Validate the settings; returns self (raises :class:`GraphError`)."""
        if self.source not in SOURCES:
            msg = f'graph source must be one of {SOURCES}, got {self.source!r}'
            raise GraphError(msg)
        if self.mode not in MODES:
            msg = f'graph mode must be one of {MODES}, got {self.mode!r}'
            raise GraphError(msg)
        if self.controller not in CONTROLLERS:
            msg = f'graph controller must be one of {CONTROLLERS}, got {self.controller!r}'
            raise GraphError(msg)
        if self.source == 'serial' and self.mode == 'lockstep':
            msg = 'graph source serial runs in real time only (mode realtime), got lockstep'
            raise GraphError(msg)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < -1:
            msg = f'graph seed must be an integer >= -1, got {self.seed!r}'
            raise GraphError(msg)
        for name in ('describe', 'live_view', 'drive'):
            if not isinstance(getattr(self, name), bool):
                msg = f'graph {name} must be true or false, got {getattr(self, name)!r}'
                raise GraphError(msg)
        port = self.live_view_port
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            msg = f'graph live_view_port must be an integer 0..65535, got {port!r}'
            raise GraphError(msg)
        return self


def package_config_dir(package: str) -> Path:
    """``share/<package>/config`` of the install, else the source tree's ``config``."""
    return share_path(package, 'config', lambda d: d.is_dir() and any(d.glob('*.yaml')))


def load_package_parameters(package: str) -> dict[str, dict[str, Any]]:
    """``{node_name: parameters}`` from the ``ros__parameters`` of ``package``'s config/*.yaml."""
    out: dict[str, dict[str, Any]] = {}
    directory = package_config_dir(package)
    for path in sorted(directory.glob('*.yaml')):
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            msg = f'cannot read {path}: {exc}'
            raise GraphError(msg) from None
        if not isinstance(data, dict):
            continue
        for node, section in data.items():
            if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
                out.setdefault(str(node), {}).update(section['ros__parameters'])
    return out


def load_bringup_settings() -> dict[str, Any]:
    """The ``graph`` and ``recorder`` sections of balancebot_bringup's config/bringup.yaml."""
    path = package_config_dir('balancebot_bringup') / 'bringup.yaml'
    try:
        return yaml.safe_load(path.read_text()) or {}
    except OSError:
        return {}
    except yaml.YAMLError as exc:
        msg = f'cannot read {path}: {exc}'
        raise GraphError(msg) from None


def config_from_settings(**overrides: Any) -> GraphConfig:
    """GraphConfig from bringup.yaml's ``graph`` section, ``overrides`` (not None) on top."""
    settings = dict(load_bringup_settings().get('graph') or {})
    names = {f.name for f in dataclasses.fields(GraphConfig)}
    unknown = sorted(set(settings) - names - {'lockstep', 'realtime'})
    if unknown:
        msg = f'bringup.yaml graph: unknown key(s) {unknown}'
        raise GraphError(msg)
    values = {k: v for k, v in settings.items() if k in names}
    values.update({k: v for k, v in overrides.items() if v is not None})
    return GraphConfig(**values).check()


def resolve_controller(name: str) -> tuple[str, dict[str, Any], str]:
    """Controller name -> (effective name, branch options, note for the report).

    ``mjaya-dflc`` uses the tuned learning rates file when it exists, else the DFLC defaults;
    when the fuzzy core itself is missing, LQR stands in. The note says what actually runs.
    """
    if name in CLASSICAL:
        return name, {}, ''
    try:
        learning = importlib.import_module('balancebot_control.learning')
    except ImportError as exc:
        return 'lqr', {}, f'{name} unavailable ({exc}): LQR runs instead'
    if name != 'mjaya-dflc':
        return name, {'learner': name}, ''
    tuned = Path(learning.TUNED_ETA_FILE)
    if tuned.is_file():
        return name, {'learner': 'dflc', 'eta_file': str(tuned)}, ''
    return name, {'learner': 'dflc', 'eta_file': ''}, (
        f'mjaya-dflc: no tuned learning rates ({tuned} absent): DFLC with the default '
        'learning rates runs (untuned)')


def drives(config: GraphConfig, scenario: Any = None) -> bool:
    """True when the graph of ``config`` has the drive node (``drive`` or a drive profile).

    ``scenario``: ``config.scenario`` already loaded (None loads it).
    """
    if config.drive:
        return True
    if scenario is None:
        from balancebot_sim.scenario import load_scenario

        scenario = load_scenario(config.scenario)
    return bool(scenario.drive)


def build_graph(config: GraphConfig, extra_nodes: list[NodeSpec] | tuple[NodeSpec, ...] = (),
                ) -> list[NodeSpec]:
    """The node list of the graph for ``config`` (see module docstring)."""
    config.check()
    params = load_package_parameters('balancebot_sim')
    params.update(load_package_parameters('balancebot_control'))
    settings = load_bringup_settings().get('graph') or {}
    mode_settings = dict(settings.get(config.mode) or {})

    def p(node: str, **values: Any) -> dict[str, Any]:
        merged = dict(params.get(node, {}))
        merged.update({k: v for k, v in values.items() if v is not None})
        merged.update(config.overrides.get(node, {}))
        return merged

    from balancebot_sim.scenario import load_scenario

    scenario = load_scenario(config.scenario)   # Ts, encoders and the drive profile, once
    common: dict[str, Any] = {'scenario': config.scenario, 'seed': config.seed}
    # The bit-exact stamp grid of the simulated plant.
    grid = float(scenario.sample_time_s) if config.source == 'sim' else 0.0
    # Replay (source none): the nodes' clock is the replayed /clock (see module docstring).
    clock: dict[str, Any] = {'use_sim_time': True} if config.source == 'none' else {}
    specs: list[NodeSpec] = []
    if config.source == 'sim':
        specs.append(NodeSpec(
            'plant', 'balancebot_sim', 'plant', 'balancebot_sim.plant_node:PlantNode',
            p('plant', mode=config.mode, duration_s=config.duration_s or None,
              initial_tilt_deg=config.initial_tilt_deg,
              command_timeout_s=mode_settings.get('plant_command_timeout_s'), **common)))
    elif config.source == 'serial':
        bridge = load_package_parameters('balancebot_bridge').get('serial_bridge', {})
        bridge = {**bridge, 'port': config.port, **config.overrides.get('serial_bridge', {})}
        specs.append(NodeSpec('serial_bridge', 'balancebot_bridge', 'serial_bridge',
                              'balancebot_bridge.bridge_node:SerialBridgeNode', bridge))
    specs.append(NodeSpec('imu_filter', 'balancebot_control', 'imu_filter',
                          'balancebot_control.imu_filter_node:ImuFilterNode',
                          p('imu_filter', sample_grid_s=grid,
                            max_age_s=None if config.source == 'sim'
                            else mode_settings.get('imu_max_age_s'), **clock)))
    effective, options, _note = resolve_controller(config.controller)
    driving = drives(config, scenario)
    # Followers of drive/reference: how long a sample waits for its reference (mode settings).
    follow: dict[str, Any] = {'drive_wait_s': mode_settings.get('drive_wait_s')} if driving \
        else {}
    if effective in CLASSICAL:
        specs.append(NodeSpec('classical', 'balancebot_control', 'classical',
                              'balancebot_control.classical_node:ClassicalNode',
                              p('classical', controller=effective, sample_grid_s=grid,
                                **follow, **common, **clock)))
    else:
        for branch in ('tilt', 'wheel'):
            name = f'{branch}_dflc'
            specs.append(NodeSpec(name, 'balancebot_control', name,
                                  'balancebot_control.branch_node:BranchNode',
                                  p(name, branch=branch, **options, **follow, **common,
                                    **clock),
                                  factory_kwargs={'branch': branch}))
        # Lockstep + driving: the fusion pairs yaw_torque_cmd by stamp (deterministic).
        yaw_paired = True if driving and config.mode == 'lockstep' else None
        specs.append(NodeSpec('fusion', 'balancebot_control', 'fusion',
                              'balancebot_control.fusion_node:FusionNode',
                              p('fusion', scenario=config.scenario,
                                stale_timeout_s=mode_settings.get('fusion_stale_timeout_s'),
                                yaw_paired=yaw_paired, **clock)))
    if driving:
        encoders = config.source != 'sim' or scenario.sensors.encoders
        specs.append(NodeSpec('drive', 'balancebot_control', 'drive',
                              'balancebot_control.drive_node:DriveNode',
                              p('drive', scenario=config.scenario, sample_grid_s=grid,
                                play_scenario=bool(scenario.drive),
                                yaw_rate_source='encoders' if encoders else 'gyro', **clock)))
    if config.source == 'sim' and not scenario.sensors.encoders:
        # The paper's prototype: no encoders, so the plant publishes no joint_states and the
        # wheel_estimator stands in for them (docs/encoderless.md); controllers unchanged.
        specs.append(NodeSpec('wheel_estimator', 'balancebot_control', 'wheel_estimator',
                              'balancebot_control.wheel_estimator_node:WheelEstimatorNode',
                              p('wheel_estimator', sample_grid_s=grid,
                                wait_for_command=config.mode == 'lockstep', **common, **clock)))
    specs.extend(watch_nodes(config, p, clock))
    specs.extend(extra_nodes)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        msg = f'graph node names must be unique, got {names}'
        raise GraphError(msg)
    return specs


def watch_nodes(config: GraphConfig, p: Any, clock: dict[str, Any]) -> list[NodeSpec]:
    """The description publisher, the odometry and the live view, as ``config`` asks.

    ``p(node, **values)`` merges a node's package parameters, ``values`` and the overrides.
    """
    if not (config.describe or config.live_view):
        return []
    specs = [
        NodeSpec('description_publisher', 'balancebot_description', 'description_publisher',
                 'balancebot_description.description_node:DescriptionPublisher',
                 {**load_package_parameters('balancebot_description').get(
                     'description_publisher', {}),
                  **config.overrides.get('description_publisher', {})}),
        NodeSpec('odometry', 'balancebot_control', 'odometry',
                 'balancebot_control.odometry_node:OdometryNode',
                 p('odometry', scenario=config.scenario, **clock)),
    ]
    if config.live_view:
        specs.append(NodeSpec('live_view', 'balancebot_bringup', 'live_view',
                              'balancebot_bringup.live_view_node:LiveViewNode',
                              {'port': config.live_view_port,
                               **config.overrides.get('live_view', {})}))
    return specs


def graph_note(config: GraphConfig) -> str:
    """What actually runs for ``config.controller`` (empty when it runs as named)."""
    return resolve_controller(config.controller)[2]


def recorded_topics(config: GraphConfig) -> list[str]:
    """Topics the recorder subscribes for ``config`` (bringup.yaml ``recorder.topics``).

    Without the simulated plant (serial, none) the ``plant/*`` topics and ``/clock`` are dropped.
    """
    settings = load_bringup_settings().get('recorder') or {}
    topics = list(settings.get('topics') or GRAPH_TOPICS)
    if drives(config):
        topics += [t for t in DRIVE_TOPICS if t not in topics]
    if config.source != 'sim':
        topics = [t for t in topics if not t.startswith('plant/') and t != '/clock']
    return topics


def launch_node_kwargs(spec: NodeSpec) -> dict[str, Any]:
    """Keyword arguments of ``launch_ros.actions.Node`` for one spec (used by the launch files)."""
    return {
        'package': spec.package,
        'executable': spec.executable,
        'name': spec.name,
        'parameters': [dict(spec.parameters)],
        'remappings': [tuple(r) for r in spec.remappings],
        'output': 'screen',
    }


LAUNCH_ARGUMENTS = {
    'source': 'sim | serial | none (serial replaces the plant by balancebot_bridge '
              'serial_bridge; none: controllers only, use_sim_time, for bag replay)',
    'mode': 'lockstep | realtime',
    'controller': ' | '.join(CONTROLLERS),
    'scenario': 'scenario name or YAML path',
    'seed': 'episode seed (-1: the scenario seed)',
    'port': 'serial port of the board (source serial)',
    'record': 'rosbag2 output directory; empty: no recording (uses ros2 bag record)',
    'tuner': 'true: add the balancebot_tuner tuner node (/tuner/tune, /tuner/cancel, '
             '/tuner/status); needs a fuzzy controller',
    'play': 'rosbag2 directory to replay (source none): ros2 bag play --clock of its '
            '/imu/data_raw and /joint_states',
    'describe': 'true: add description_publisher (latched robot_description) and odometry '
                '(odom, and /tf odom -> base_link)',
    'live_view': 'true: add the live_view node (Foxglove WebSocket on 127.0.0.1; implies '
                 'describe)',
    'live_view_port': 'TCP port of the live view (default 8765)',
    'drive': 'true: add the drive node (cmd_vel -> drive/reference + yaw_torque_cmd; '
             'automatic, playing the profile, for a scenario with a drive profile)',
}


#: What a replay publishes into the controllers-only graph (source none): the raw sensor streams.
REPLAY_TOPICS = ('/imu/data_raw', '/joint_states')


def bag_play_command(bag: str, config: GraphConfig) -> list[str]:
    """``ros2 bag play`` of ``bag``'s sensor streams with ``--clock`` (launch ``play:=``).

    Only into the controllers-only graph: a plant or bridge would publish the same topics.
    """
    if config.source != 'none':
        msg = (f'play: a bag replays into the controllers-only graph (source none), got source '
               f'{config.source!r}')
        raise GraphError(msg)
    return ['ros2', 'bag', 'play', bag, '--clock', '--topics', *REPLAY_TOPICS]


def tuner_graph_config(config: GraphConfig) -> GraphConfig:
    """``config`` made ready for the tuner node: fuzzy branches, lockstep, plant waits for reset.

    The tuner sets the learning rates of ``tilt_dflc``/``wheel_dflc`` and resets the plant per
    candidate, so the controller must be a fuzzy one and the plant must not start on its own.
    """
    if config.controller in CLASSICAL:
        msg = (f'tuner: the tuner sets the learning rates of tilt_dflc and wheel_dflc; controller '
               f'{config.controller!r} has none (use one of {FUZZY})')
        raise GraphError(msg)
    if config.mode != 'lockstep' or config.source != 'sim':
        msg = (f'tuner: the tuner runs lockstep episodes of the simulated plant, got source '
               f'{config.source!r}, mode {config.mode!r}')
        raise GraphError(msg)
    overrides = {k: dict(v) for k, v in config.overrides.items()}
    overrides.setdefault('plant', {})['autostart'] = False
    return dataclasses.replace(config, overrides=overrides).check()


def config_from_launch_values(values: dict[str, str]) -> GraphConfig:
    """GraphConfig from resolved launch-argument strings (empty strings keep the defaults)."""
    typed: dict[str, Any] = {k: v for k, v in values.items()
                             if k in ('source', 'mode', 'controller', 'scenario', 'port') and v}
    for key in ('seed', 'live_view_port'):
        if values.get(key):
            try:
                typed[key] = int(values[key])
            except ValueError:
                msg = f'launch argument {key} must be an integer, got {values[key]!r}'
                raise GraphError(msg) from None
    for key in ('describe', 'live_view', 'drive'):
        text = values.get(key, '').strip().lower()
        if text:
            if text not in TRUE_WORDS + FALSE_WORDS:
                msg = f'launch argument {key} must be true or false, got {values[key]!r}'
                raise GraphError(msg)
            typed[key] = text in TRUE_WORDS
    return config_from_settings(**typed)


TRUE_WORDS = ('true', '1', 'yes', 'on')
FALSE_WORDS = ('false', '0', 'no', 'off')
