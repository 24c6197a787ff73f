"""Packaging checks across the six packages: cores import without rclpy, manifests match, layering.

* Every module that is not a ROS node (``*_node.py``) imports with ``sys.modules['rclpy'] = None``
  (the style guide's first lesson), so the numerical cores, CLIs and runners never pull rclpy in
  at import time.
* ``package.xml`` declares an ``exec_depend`` for every non-stdlib module the package imports
  (anywhere in its sources and launch files), a ``test_depend`` (or ``exec_depend``) for every one
  its tests (``test/``) import, and every declared ``exec_depend`` is used (imported, named in a
  string for a dynamic import: ``'pkg/msg/Type'``, ``'pkg.module:Class'``, or a command a launch
  file runs: :data:`COMMAND_DEPENDS`).
* Every dependency is a real key: a workspace package, a ROS 2 Jazzy package
  (:data:`ROS_PACKAGES`) or a rosdep key (:data:`ROSDEP`); imports without any rosdep key are
  pip-only (:data:`PIP_ONLY`) and explained in a comment of that package.xml.
* Layering (:data:`LAYERS`): each package depends only on packages of lower layers (no upward or
  cyclic dependency, whatever the tag: colcon orders by test dependencies too), and the robot
  driver ``balancebot_bridge`` pulls in neither the tuner nor matplotlib, even transitively.

The workspace-level ``test/`` folder belongs to no package (it needs the whole workspace).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'
#: Bottom to top: a package may depend on packages of lower layers only.
LAYERS: tuple[tuple[str, ...], ...] = (
    ('balancebot_node_helpers',),
    ('balancebot_sim',),
    ('balancebot_control',),
    ('balancebot_bridge', 'balancebot_tuner', 'balancebot_description'),
    ('balancebot_bringup',),
)
PACKAGES = tuple(p for layer in LAYERS for p in layer)
#: Python import name -> rosdep key. Each key checked in ros/rosdistro (commit 8468e88,
#: 2026-08-22): rosdep/python.yaml has python3-numpy, python3-scipy, python3-yaml,
#: python3-serial, python3-matplotlib, python3-tqdm, python3-pytest, python3-hypothesis,
#: python-cobs-pip and python3-rosbags-pip (the ``-pip`` keys make rosdep install from PyPI).
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
          'serial': 'python3-serial', 'matplotlib': 'python3-matplotlib',
          'tqdm': 'python3-tqdm', 'pytest': 'python3-pytest',
          'hypothesis': 'python3-hypothesis', 'cobs': 'python-cobs-pip',
          'rosbags': 'python3-rosbags-pip'}
#: rosdep keys without an import: the pytest-timeout plugin (pyproject's ``--timeout``).
TEST_PLUGINS = {'python3-pytest-timeout'}
#: ROS 2 packages released for Jazzy (jazzy/distribution.yaml of the same rosdistro commit).
ROS_PACKAGES = {'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'nav_msgs', 'std_srvs',
                'rosgraph_msgs', 'rcl_interfaces', 'diagnostic_msgs', 'launch', 'launch_ros',
                'ament_index_python', 'ros2bag', 'rosbag2_storage_mcap', 'builtin_interfaces',
                'tf2_msgs'}
#: Imports with no rosdep key at all (pip-only, pinned in requirements.txt): PyPI name.
PIP_ONLY = {'skfuzzy': 'scikit-fuzzy', 'crc': 'crc', 'distributed': 'distributed',
            'dask': 'dask', 'yourdfpy': 'yourdfpy', 'foxglove': 'foxglove-sdk',
            'websockets': 'websockets'}
#: Dependencies of commands a launch file runs (not imports): key -> text the sources must hold.
COMMAND_DEPENDS = {'ros2bag': "'ros2', 'bag'", 'rosbag2_storage_mcap': "'mcap'"}
#: Test files that import a package ABOVE theirs (integration tests; a test_depend would make a
#: dependency cycle): (package, test file) -> the upper packages. Explained in package.xml.
UPWARD_TEST_IMPORTS = {
    ('balancebot_control', 'test_classical_lqr.py'): {'balancebot_tuner'},
    ('balancebot_control', 'test_classical_pid.py'): {'balancebot_tuner'},
    ('balancebot_control', 'test_fuzzy_controllers.py'): {'balancebot_tuner'},
    ('balancebot_control', 'test_batch_control_episodes.py'): {'balancebot_tuner'},
    ('balancebot_bridge', 'test_bridge_firmware.py'): {'balancebot_bringup'},
    ('balancebot_bridge', 'test_bridge_simavr.py'): {'balancebot_bringup'},
    ('balancebot_bridge', 'test_bridge_node.py'): {'balancebot_bringup'},
    ('balancebot_tuner', 'test_tuner_node_graph.py'): {'balancebot_bringup'},
    ('balancebot_tuner', 'test_tuner_node_settings.py'): {'balancebot_bringup'},
    ('balancebot_sim', 'test_encoders_plant_node.py'): {'balancebot_bringup',
                                                        'balancebot_control'},
    ('balancebot_control', 'test_wheel_estimator.py'): {'balancebot_tuner'},
    ('balancebot_control', 'test_wheel_estimator_graph.py'): {'balancebot_tuner',
                                                              'balancebot_bringup'},
    ('balancebot_control', 'test_wheel_estimator_node.py'): {'balancebot_bringup'},
    ('balancebot_sim', 'test_plant_node_yaw.py'): {'balancebot_bringup', 'balancebot_control'},
    ('balancebot_sim', 'test_sim_golden.py'): {'balancebot_tuner'},
    ('balancebot_control', 'test_fusion_yaw.py'): {'balancebot_bringup'},
    ('balancebot_control', 'test_fusion_yaw_graph.py'): {'balancebot_bringup'},
}


def _sources(package: str) -> list[Path]:
    root = SRC / package
    return sorted((root / package).glob('*.py')) + sorted((root / 'launch').glob('*.py'))


def _tests(package: str) -> list[Path]:
    return sorted((SRC / package / 'test').rglob('*.py'))


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in ``path`` (function-level ones included).

    ``pytest.importorskip('pkg.module')`` counts as an import of ``pkg``.
    """
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split('.')[0])
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == 'importorskip' and node.args
              and isinstance(node.args[0], ast.Constant)):
            names.add(str(node.args[0].value).split('.')[0])
    return names


def _all_imports(paths: list[Path]) -> set[str]:
    return set().union(set(), *(_imports(p) for p in paths))


def _depends(package: str, *tags: str) -> set[str]:
    root = ElementTree.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for tag in tags or ('exec_depend',) for e in root.iter(tag)}


def _keys(package: str, imported: set[str]) -> set[str]:
    """Rosdep keys / package names of the non-stdlib imports (pip-only ones left out)."""
    third_party = {m for m in imported
                   if m not in sys.stdlib_module_names and m not in ('__future__', package)}
    return {ROSDEP.get(m, m) for m in third_party} - set(PIP_ONLY)


def _layer(package: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if package in layer)


def test_layers_name_every_package_once():
    found = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
    assert sorted(PACKAGES) == found


@pytest.mark.parametrize('package', PACKAGES)
def test_every_module_but_the_nodes_imports_without_rclpy(package):
    modules = [f'{package}.{p.stem}' for p in sorted((SRC / package / package).glob('*.py'))
               if p.stem != '__init__' and not p.stem.endswith('_node')]
    assert modules
    code = "import sys; sys.modules['rclpy'] = None\n" + ''.join(
        f'import {m}\n' for m in modules)
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=False, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_what_the_package_imports(package):
    declared = _depends(package)
    runtime = [p for p in _sources(package) if p.name != 'testing.py']
    needed = _keys(package, _all_imports(runtime))
    assert sorted(needed - declared) == [], f'{package}: imported but not in package.xml'
    # A package's test helpers (testing.py) may also use its test_depends.
    helpers = [p for p in _sources(package) if p.name == 'testing.py']
    missing = _keys(package, _all_imports(helpers)) - declared - _depends(package, 'test_depend')
    assert sorted(missing) == [], f'{package}: testing.py imports undeclared modules'
    text = '\n'.join(p.read_text() for p in _sources(package))
    unused = {d for d in declared - needed
              if f"'{d}/msg/" not in text and f"'{d}." not in text
              and not (d in COMMAND_DEPENDS and COMMAND_DEPENDS[d] in text)}
    assert sorted(unused) == [], f'{package}: exec_depend never imported'


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_what_the_tests_import(package):
    declared = _depends(package, 'exec_depend', 'test_depend')
    missing: dict[str, list[str]] = {}
    for path in _tests(package):
        upward = UPWARD_TEST_IMPORTS.get((package, path.name), set())
        for key in sorted(_keys(package, _imports(path)) - declared - upward):
            missing.setdefault(key, []).append(path.name)
    assert missing == {}, f'{package}: test imports without a test_depend'
    # The pytest-timeout plugin has no import: pyproject.toml's addopts need it for every run.
    assert _depends(package, 'test_depend') >= TEST_PLUGINS


def test_upward_test_imports_are_current():
    """Every listed integration test still imports exactly those upper packages."""
    for (package, name), upper in UPWARD_TEST_IMPORTS.items():
        path = SRC / package / 'test' / name
        assert path.is_file(), f'{package}/test/{name} listed but absent'
        above = {m for m in _imports(path) if m in PACKAGES and _layer(m) > _layer(package)}
        assert above == upper, f'{package}/test/{name}'


@pytest.mark.parametrize('package', PACKAGES)
def test_every_dependency_is_a_real_key(package):
    keys = set(PACKAGES) | set(ROSDEP.values()) | TEST_PLUGINS | ROS_PACKAGES
    tags = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'build_export_depend')
    unknown = _depends(package, *tags) - keys
    assert sorted(unknown) == [], f'{package}: not a workspace package, ROS package or rosdep key'


@pytest.mark.parametrize('package', PACKAGES)
def test_pip_only_imports_are_explained_in_package_xml(package):
    imported = _all_imports(_sources(package) + _tests(package))
    xml = (SRC / package / 'package.xml').read_text()
    comments = ' '.join(xml.split('<!--')[i].split('-->')[0]
                        for i in range(1, xml.count('<!--') + 1))
    for module in sorted(imported & set(PIP_ONLY)):
        assert module in comments or PIP_ONLY[module] in comments, (
            f'{package}/package.xml: no comment on the pip-only {module}')
    for (owner, name), upper in UPWARD_TEST_IMPORTS.items():
        if owner == package:
            assert name in comments and all(u in comments for u in upper), (
                f'{package}/package.xml: no comment on {name}')


def test_pip_installed_dependencies_are_pinned_in_requirements():
    """The pip-only imports and the PyPI packages behind ``-pip`` rosdep keys are pinned."""
    pinned = {line.split('==')[0].strip().lower()
              for line in (SRC.parent / 'requirements.txt').read_text().splitlines()
              if '==' in line and not line.lstrip().startswith('#')}
    via_pip = set(PIP_ONLY.values()) | {m for m, key in ROSDEP.items() if key.endswith('-pip')}
    assert sorted(via_pip - pinned) == []


@pytest.mark.parametrize('package', PACKAGES)
def test_dependencies_point_down_the_layers(package):
    tags = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'build_export_depend')
    workspace = _depends(package, *tags) & set(PACKAGES)
    upward = sorted(d for d in workspace if _layer(d) >= _layer(package))
    assert upward == [], f'{package} depends on packages of its own or a higher layer'


def test_dependency_graph_is_acyclic_and_the_driver_stays_light():
    tags = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'build_export_depend')
    edges = {p: _depends(p, *tags) & set(PACKAGES) for p in PACKAGES}
    order: list[str] = []
    pending = dict(edges)
    while pending:
        ready = sorted(p for p, deps in pending.items() if deps <= set(order))
        assert ready, f'dependency cycle among {sorted(pending)}'
        order += ready
        for p in ready:
            del pending[p]

    def closure(package: str) -> set[str]:
        seen, todo = set(), [package]
        while todo:
            for dep in _depends(todo.pop()):
                if dep not in seen:
                    seen.add(dep)
                    if dep in PACKAGES:
                        todo.append(dep)
        return seen

    driver = closure('balancebot_bridge')
    assert 'balancebot_tuner' not in driver and 'balancebot_bringup' not in driver
    assert 'python3-matplotlib' not in driver
    assert 'python3-matplotlib' in closure('balancebot_bringup')   # the check sees transitively
