"""Scenario: initial state, plant, actuator, noise, sensors, disturbances, drive profile (YAML).

CONTRACT (field names are used by the runner, the plant node, the tuner and the HIL board; keep
them): see the dataclasses below. ``load_scenario(name_or_path, overrides)`` merges a partial
YAML (or dict) over the defaults and rejects unknown keys, wrong types and out-of-range values
with a :class:`ScenarioError` whose message names the offending key (dotted path, list items by
index, e.g. ``disturbances.0.t_s``).

The defaults (``Scenario()``) are the paper's Case 1: Table 2 plant, 8 deg initial tilt, the
3 N*m / 0.02 s impulse at t = 2 s, sigma_process = 0.05, sigma_sensor = 0.03. A file may name
``base: case2`` (a built-in name or a path) to merge over another scenario instead.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

import yaml

from balancebot_sim.dynamics import PlantParams, PlantParamsError

SCENARIO_DIR = Path(__file__).resolve().parent / 'scenarios'
DISTURBANCE_KINDS = ('pulse', 'fan')
ACCEL_RANGES_G = (2, 4, 8, 16)
GYRO_RANGES_DPS = (250, 500, 1000, 2000)


class ScenarioError(ValueError):
    """A scenario file or dict is invalid; the message names the key."""


@dataclass(frozen=True)
class InitialState:
    """Initial state in user units (degrees for the tilt)."""

    x_m: float = 0.0
    x_dot_mps: float = 0.0
    theta_deg: float = 8.0
    theta_dot_dps: float = 0.0


@dataclass(frozen=True)
class ActuatorParams:
    """Motor/driver model between the commanded and the applied wheel torque (both wheels).

    Every torque is the TOTAL of the two wheels. Defaults and their sources: docs/model.md
    ("Actuator"). The ``motor_*``/voltage fields are used only when ``motor_model`` is true.

    torque_limit_nm : saturation of the applied torque, N*m (2 x 1.0 N*m: the stall torque of a
        12 V JGB37-520-class 1:50 gear motor at the 10 V the L298N leaves).
    dead_zone_nm : static-friction dead zone, N*m: ``|tau| <= dz`` gives 0, beyond it
        ``sign(tau) (|tau| - dz)``.
    motor_model : True: torque command -> PWM duty -> voltage -> torque with back-EMF.
    supply_voltage_v : battery voltage at the L298N, V (3S Li-ion / 12 V pack).
    driver_drop_v : L298N saturation drop (two bipolar switches in the current path), V.
    rated_voltage_v : voltage at which the stall torque and no-load speed are specified, V.
    stall_torque_nm : stall torque of ONE motor at the rated voltage, N*m (output shaft).
    no_load_speed_radps : no-load speed of ONE motor at the rated voltage, rad/s (200 rpm).
    pwm_levels : PWM resolution (Arduino ``analogWrite`` 0..255); 0 disables quantization.
    command_delay_steps : transport delay between the controller and the motors, in control
        periods: the command issued at sample k is applied over period k + d (0 N*m over the
        first d periods). 0 = the paper's timeline; the robustness family draws 0 or 1.
    """

    torque_limit_nm: float = 2.0
    dead_zone_nm: float = 0.0
    motor_model: bool = False  # True: PWM duty -> voltage -> torque with back-EMF (actuator.py)
    supply_voltage_v: float = 12.0
    driver_drop_v: float = 2.0
    rated_voltage_v: float = 12.0
    stall_torque_nm: float = 1.2
    no_load_speed_radps: float = 20.94
    pwm_levels: int = 255
    command_delay_steps: int = 0


@dataclass(frozen=True)
class NoiseParams:
    """Paper Section 4 noise levels; where each is injected is documented in docs/model.md.

    process_std : sigma_process; white generalized accelerations of intensity ``process_std``
        (rad/s per sqrt(s) on theta_dot, m/s per sqrt(s) on x_dot): velocity increments of std
        ``process_std * sqrt(Ts)`` per period.
    sensor_std : sigma_sensor; gyro white noise std in rad/s and accelerometer white noise std
        ``sensor_std * g`` in m/s^2 per axis, added before quantization.
    """

    process_std: float = 0.05
    sensor_std: float = 0.03


@dataclass(frozen=True)
class SensorParams:
    """MPU6050 and wheel-encoder model (sensors.py); defaults in docs/model.md ("Sensors").

    imu_height_m : height of the MPU6050 above the axle along the body z axis, m.
    accel_range_g : accelerometer full scale (2, 4, 8, 16 g; 4 g = 8192 LSB/g).
    gyro_range_dps : gyro full scale (250, 500, 1000, 2000 deg/s; 500 = 65.5 LSB/(deg/s)).
    gyro_bias_dps : constant pitch-rate (y) bias, deg/s; None draws all three axes from
        N(0, gyro_bias_std_dps) with the scenario's generator at reset.
    gyro_bias_std_dps : std of the drawn bias per axis, deg/s.
    encoder_counts_per_rev : counts per wheel revolution (11-pulse Hall encoder x 4 edges x
        1:50 gearbox = 2200).
    quantize : False reports unquantized (but still noisy) values, for tests and analysis.
    encoders : False models the paper's prototype, which has no wheel encoders: the samples carry
        NaN wheel angles/velocities and zero counts, and the estimator builds x, x_dot from the
        IMU and the commanded torque instead (docs/encoderless.md).
    """

    imu_height_m: float = 0.10
    accel_range_g: int = 4
    gyro_range_dps: int = 500
    gyro_bias_dps: float | None = None
    gyro_bias_std_dps: float = 1.0
    encoder_counts_per_rev: int = 2200
    quantize: bool = True
    encoders: bool = True


@dataclass(frozen=True)
class Disturbance:
    """External load on the body during ``[t_s, t_s + duration_s)``: torque (N*m) and/or force (N).

    kind : ``'pulse'`` (impulse torque, push) or ``'fan'`` (continuous force, optionally with
        slow random gusts: a first-order Gauss-Markov force of std ``gust_std_n`` and time
        constant ``gust_time_constant_s`` added to ``force_n``).
    torque_nm : torque on the body about +y (forward lean positive), N*m.
    force_n : horizontal force at the body centre of mass along +x, N.
    """

    t_s: float
    duration_s: float
    torque_nm: float = 0.0
    force_n: float = 0.0
    kind: str = 'pulse'
    gust_std_n: float = 0.0
    gust_time_constant_s: float = 2.0


PAPER_IMPULSE = Disturbance(t_s=2.0, duration_s=0.02, torque_nm=3.0)


@dataclass(frozen=True)
class DriveCommand:
    """One step of a scripted drive (a cmd_vel played by time; issue #13).

    t_s : the command holds from this time on (until the next command), s, >= 0.
    speed_mps : forward-speed set-point, m/s, ``|v| <= 2``.
    yaw_rate_dps : yaw-rate set-point, deg/s (positive turns left, +z, REP-103), ``|r| <= 360``.
    """

    t_s: float
    speed_mps: float = 0.0
    yaw_rate_dps: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One episode's complete description; same scenario + same seed => same trajectory."""

    name: str = 'case1'
    duration_s: float = 10.0
    sample_time_s: float = 0.01
    initial_state: InitialState = field(default_factory=InitialState)
    plant: PlantParams = field(default_factory=PlantParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    disturbances: tuple[Disturbance, ...] = (PAPER_IMPULSE,)
    seed: int = 0
    fall_limit_deg: float = 45.0
    rk4_substeps: int = 4
    x_ref_m: float = 0.0
    theta_ref_deg: float = 0.0
    sensors: SensorParams = field(default_factory=SensorParams)
    # Scripted drive profile (t_s strictly increasing); empty: no driving (the paper scenarios).
    drive: tuple[DriveCommand, ...] = ()

    @property
    def steps(self) -> int:
        """Number of control periods in the episode."""
        return round(self.duration_s / self.sample_time_s)

    @property
    def drive_change_times(self) -> tuple[float, ...]:
        """The ``t_s`` of every drive command, s (empty without a drive profile)."""
        return tuple(c.t_s for c in self.drive)

    def drive_command_at(self, t_s: float) -> tuple[float, float]:
        """``(speed_mps, yaw_rate_radps)`` commanded at ``t_s``, m/s and rad/s.

        The last command with ``c.t_s <= t_s``; ``(0.0, 0.0)`` before the first command or
        without a profile.
        """
        speed = yaw_rate = 0.0
        for c in self.drive:
            if c.t_s > t_s:
                break
            speed, yaw_rate = c.speed_mps, math.radians(c.yaw_rate_dps)
        return speed, yaw_rate


# --------------------------------------------------------------------------- validation

_INF = math.inf
# dotted key (without list indices) -> (low, high, low_inclusive, high_inclusive)
_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    'duration_s': (0.0, 3600.0, False, True),
    'sample_time_s': (0.0, 0.1, False, True),
    'seed': (0, 2**63 - 1, True, True),
    'fall_limit_deg': (0.0, 90.0, False, True),
    'rk4_substeps': (1, 1000, True, True),
    'theta_ref_deg': (-45.0, 45.0, True, True),
    'initial_state.theta_deg': (-90.0, 90.0, False, False),
    'plant.body_mass_kg': (0.0, _INF, False, False),
    'plant.chassis_mass_kg': (0.0, _INF, True, False),
    'plant.com_distance_m': (0.0, _INF, False, False),
    'plant.wheel_radius_m': (0.0, _INF, False, False),
    'plant.wheel_mass_kg': (0.0, _INF, True, False),
    'plant.wheel_base_m': (0.0, _INF, True, False),
    'plant.gravity_mps2': (0.0, _INF, False, False),
    'plant.body_inertia_com_kgm2': (0.0, _INF, True, False),
    'plant.wheel_inertia_kgm2': (0.0, _INF, True, False),
    'plant.damping_x_nspm': (0.0, _INF, True, False),
    'plant.damping_theta_nmspr': (0.0, _INF, True, False),
    'plant.yaw_inertia_kgm2': (0.0, _INF, False, False),
    'plant.damping_yaw_nmspr': (0.0, _INF, True, False),
    'actuator.torque_limit_nm': (0.0, _INF, False, False),
    'actuator.dead_zone_nm': (0.0, _INF, True, False),
    'actuator.supply_voltage_v': (0.0, _INF, False, False),
    'actuator.driver_drop_v': (0.0, _INF, True, False),
    'actuator.rated_voltage_v': (0.0, _INF, False, False),
    'actuator.stall_torque_nm': (0.0, _INF, False, False),
    'actuator.no_load_speed_radps': (0.0, _INF, False, False),
    'actuator.pwm_levels': (0, 65535, True, True),
    'actuator.command_delay_steps': (0, 100, True, True),
    'noise.process_std': (0.0, _INF, True, False),
    'noise.sensor_std': (0.0, _INF, True, False),
    'sensors.imu_height_m': (-1.0, 1.0, True, True),
    'sensors.gyro_bias_std_dps': (0.0, _INF, True, False),
    'sensors.encoder_counts_per_rev': (1, 10**7, True, True),
    'disturbances.t_s': (0.0, _INF, True, False),
    'disturbances.duration_s': (0.0, _INF, False, True),  # inf: until the end of the episode
    'disturbances.gust_std_n': (0.0, _INF, True, False),
    'disturbances.gust_time_constant_s': (0.0, _INF, False, False),
    'drive.t_s': (0.0, _INF, True, False),
    'drive.speed_mps': (-2.0, 2.0, True, True),
    'drive.yaw_rate_dps': (-360.0, 360.0, True, True),
}
_CHOICES: dict[str, tuple[Any, ...]] = {
    'sensors.accel_range_g': ACCEL_RANGES_G,
    'sensors.gyro_range_dps': GYRO_RANGES_DPS,
    'disturbances.kind': DISTURBANCE_KINDS,
}
_ALLOW_INF = {'disturbances.duration_s'}


def _range_key(key: str) -> str:
    """Dotted key without list indices: ``disturbances.0.t_s`` -> ``disturbances.t_s``."""
    return '.'.join(p for p in key.split('.') if not p.isdigit())


def _type_name(tp: Any) -> str:
    if isinstance(tp, types.UnionType):
        return ' or '.join(_type_name(a) for a in tp.__args__)
    return 'null' if tp is type(None) else getattr(tp, '__name__', str(tp))


def _convert_scalar(tp: Any, value: Any, key: str) -> Any:
    """Check/convert one scalar against annotation ``tp``; raise naming ``key``."""
    if isinstance(tp, types.UnionType):
        if value is None and type(None) in tp.__args__:
            return None
        inner = [a for a in tp.__args__ if a is not type(None)]
        return _convert_scalar(inner[0], value, key)
    ok = False
    if tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok:
            value = float(value)
            if not math.isfinite(value) and not (
                    _range_key(key) in _ALLOW_INF and value == math.inf):
                msg = f'scenario key {key}: must be finite, got {value!r}'
                raise ScenarioError(msg)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is bool:
        ok = isinstance(value, bool)
    elif tp is str:
        ok = isinstance(value, str) and value != ''
    if not ok:
        msg = (f'scenario key {key}: expected {_type_name(tp)}, got '
               f'{type(value).__name__} {value!r}')
        raise ScenarioError(msg)
    _check_range(key, value)
    return value


def _check_range(key: str, value: Any) -> None:
    rkey = _range_key(key)
    if rkey in _CHOICES and value not in _CHOICES[rkey]:
        msg = f'scenario key {key}: must be one of {list(_CHOICES[rkey])}, got {value!r}'
        raise ScenarioError(msg)
    if rkey not in _RANGES or value is None:
        return
    lo, hi, lo_inc, hi_inc = _RANGES[rkey]
    above = value >= lo if lo_inc else value > lo
    below = value <= hi if hi_inc else value < hi
    if not (above and below):
        interval = f'{"[" if lo_inc else "("}{lo}, {hi}{"]" if hi_inc else ")"}'
        msg = f'scenario key {key}: {value!r} is out of range {interval}'
        raise ScenarioError(msg)


def _build(cls: type, data: Any, prefix: str, base: Any) -> Any:
    """Instance of dataclass ``cls`` from mapping ``data`` merged over ``base`` (or defaults)."""
    where = prefix.rstrip('.') or 'scenario'
    if not isinstance(data, Mapping):
        msg = f'scenario key {where}: expected a mapping, got {type(data).__name__} {data!r}'
        raise ScenarioError(msg)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            msg = (f'scenario key {prefix}{k}: unknown key (allowed in {where}: '
                   f'{", ".join(fields)})')
            raise ScenarioError(msg)
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = prefix + name
        tp = hints[name]
        if name not in data:
            if base is not None:
                values[name] = getattr(base, name)
            elif (f.default is dataclasses.MISSING
                  and f.default_factory is dataclasses.MISSING):
                msg = f'scenario key {key}: required'
                raise ScenarioError(msg)
            continue
        value = data[name]
        if dataclasses.is_dataclass(tp):
            sub_base = getattr(base, name) if base is not None else None
            values[name] = _build(tp, value, key + '.', sub_base)
        elif getattr(tp, '__origin__', None) is tuple:
            item_tp = tp.__args__[0]
            if not isinstance(value, list | tuple):
                msg = f'scenario key {key}: expected a list, got {type(value).__name__}'
                raise ScenarioError(msg)
            values[name] = tuple(_build(item_tp, item, f'{key}.{i}.', None)
                                 for i, item in enumerate(value))
        else:
            values[name] = _convert_scalar(tp, value, key)
    _check_cross(cls, values, prefix)
    try:
        return cls(**values)
    except (PlantParamsError, TypeError, ValueError) as exc:
        msg = f'scenario key {where}: {exc}'
        raise ScenarioError(msg) from None


def _check_cross(cls: type, values: dict[str, Any], prefix: str) -> None:
    """Constraints between fields of one block."""
    if cls is ActuatorParams:
        if values['dead_zone_nm'] >= values['torque_limit_nm']:
            msg = (f'scenario key {prefix}dead_zone_nm: {values["dead_zone_nm"]!r} must be '
                   f'below {prefix}torque_limit_nm {values["torque_limit_nm"]!r}')
            raise ScenarioError(msg)
        if values['driver_drop_v'] >= values['supply_voltage_v']:
            msg = (f'scenario key {prefix}driver_drop_v: {values["driver_drop_v"]!r} must be '
                   f'below {prefix}supply_voltage_v {values["supply_voltage_v"]!r}')
            raise ScenarioError(msg)
    if cls is Scenario:
        steps = values['duration_s'] / values['sample_time_s']
        if round(steps) < 1:
            msg = (f'scenario key {prefix}duration_s: {values["duration_s"]!r} is shorter '
                   f'than one {prefix}sample_time_s')
            raise ScenarioError(msg)
        drive = values['drive']
        for i in range(1, len(drive)):
            if not drive[i].t_s > drive[i - 1].t_s:
                msg = (f'scenario key {prefix}drive.{i}.t_s: {drive[i].t_s!r} must be after '
                       f'{prefix}drive.{i - 1}.t_s {drive[i - 1].t_s!r} (strictly increasing)')
                raise ScenarioError(msg)
    if cls is SensorParams and values['gyro_bias_dps'] is not None \
            and abs(values['gyro_bias_dps']) >= values['gyro_range_dps']:
        msg = (f'scenario key {prefix}gyro_bias_dps: {values["gyro_bias_dps"]!r} exceeds '
               f'{prefix}gyro_range_dps {values["gyro_range_dps"]!r}')
        raise ScenarioError(msg)


# --------------------------------------------------------------------------- public API

def scenario_names() -> list[str]:
    """Built-in scenario names (``scenarios/*.yaml`` package data): case1, case2, drive, ..."""
    return sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml'))


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Plain nested dict (lists, no tuples) that :func:`scenario_from_dict` turns back into it."""
    def plain(obj: Any) -> Any:
        if isinstance(obj, tuple | list):
            return [plain(o) for o in obj]
        if isinstance(obj, dict):
            return {k: plain(v) for k, v in obj.items()}
        return obj
    return plain(dataclasses.asdict(scenario))


def scenario_from_dict(data: Mapping[str, Any], base: Scenario | None = None,
                       source: str = '') -> Scenario:
    """Validate ``data`` and merge it over ``base`` (default: ``Scenario()``, i.e. case1).

    A top-level ``base`` key (built-in name or path) selects the scenario to merge over.
    """
    if not isinstance(data, Mapping):
        msg = f'scenario {source or "data"}: expected a mapping at top level, got {data!r}'
        raise ScenarioError(msg)
    data = dict(data)
    if 'base' in data:
        base_name = data.pop('base')
        if not isinstance(base_name, str):
            msg = f'scenario key base: expected a scenario name or path, got {base_name!r}'
            raise ScenarioError(msg)
        base = load_scenario(base_name)
    return _build(Scenario, data, '', base if base is not None else Scenario())


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``data['a']['b'][0]['c'] = value`` for ``key = 'a.b.0.c'`` (in place)."""
    parts = key.split('.')
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        where = '.'.join(parts[:i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                msg = f'scenario key {where}: no list item {part!r} (length {len(node)})'
                raise ScenarioError(msg)
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node or not isinstance(node[part], dict | list):
                msg = f'scenario key {where}: unknown key or not a block'
                raise ScenarioError(msg)
            node = node[part]
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            msg = f'scenario key {key}: no list item {last!r} (length {len(node)})'
            raise ScenarioError(msg)
        node[int(last)] = value
    else:
        node[last] = value


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any] | None) -> Scenario:
    """Scenario with dotted-key overrides, e.g. ``{'seed': 3, 'initial_state.theta_deg': 12}``.

    Values may also be nested mappings (``{'noise': {'sensor_std': 0.0}}``: merged) or lists
    (``{'disturbances': []}``: replaced). Validated like a file.
    """
    if not overrides:
        return scenario
    data = scenario_to_dict(scenario)
    for key, value in overrides.items():
        if not isinstance(key, str) or not key:
            msg = f'scenario override key {key!r}: expected a dotted string'
            raise ScenarioError(msg)
        if isinstance(value, Mapping):
            for sub, sub_value in _flatten(value, key).items():
                set_dotted(data, sub, sub_value)
        else:
            set_dotted(data, key, value)
    return _build(Scenario, data, '', Scenario())


def _flatten(mapping: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in mapping.items():
        key = f'{prefix}.{k}'
        if isinstance(v, Mapping):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def load_scenario(name_or_path: str | Path,
                  overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Built-in scenario by name (:func:`scenario_names`) or a YAML file, plus overrides.

    Partial files merge over the defaults (``Scenario()`` = case1) or over ``base:``.
    """
    name = str(name_or_path)
    path = SCENARIO_DIR / f'{name}.yaml' if name in scenario_names() else Path(name)
    if not path.is_file():
        msg = (f'scenario {name!r}: not a built-in ({", ".join(scenario_names())}) '
               f'and no such file')
        raise ScenarioError(msg)
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except yaml.YAMLError as exc:
        msg = f'scenario {path}: invalid YAML: {exc}'
        raise ScenarioError(msg) from None
    scenario = scenario_from_dict({} if data is None else data, source=str(path))
    return apply_overrides(scenario, overrides)


def dump_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write ``scenario`` as a complete YAML file that :func:`load_scenario` reads back."""
    text = yaml.safe_dump(scenario_to_dict(scenario), sort_keys=False)
    Path(path).write_text(text, encoding='utf-8')
