"""Packaging checks across the six packages: cores import without rclpy, package.xml matches.

* Every module that is not a ROS node (``*_node.py``) imports with ``sys.modules['rclpy'] = None``
  (the style guide's first lesson), so the numerical cores, CLIs and runners never pull rclpy in
  at import time.
* ``package.xml`` declares an ``exec_depend`` for every non-stdlib module the package imports
  (anywhere in its sources and launch files; rosdep keys for the Python ones), and every declared
  ``exec_depend`` is used (imported, or named in a string for a dynamic import: ``'pkg/msg/Type'``,
  ``'pkg.module:Class'``).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'
PACKAGES = ('balancebot_node_helpers', 'balancebot_sim', 'balancebot_control', 'balancebot_bridge',
            'balancebot_tuner', 'balancebot_bringup')
#: Python import name -> rosdep key.
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
          'serial': 'python3-serial', 'matplotlib': 'python3-matplotlib',
          'tqdm': 'python3-tqdm', 'pytest': 'python3-pytest'}
#: Imports deliberately not declared; each is explained in a comment of that package.xml.
UNDECLARED = {
    'balancebot_bridge': {'cobs': 'no rosdep key',
                          'balancebot_bringup': 'hil.py only; declaring it makes a cycle'},
    'balancebot_bringup': {'rosbags': 'no rosdep key'},
}


def _sources(package: str) -> list[Path]:
    root = SRC / package
    return sorted((root / package).glob('*.py')) + sorted((root / 'launch').glob('*.py'))


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in ``path`` (function-level ones included)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split('.')[0])
    return names


def _depends(package: str, tag: str = 'exec_depend') -> set[str]:
    root = ElementTree.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for e in root.iter(tag)}


def _needed(package: str, imported: set[str]) -> set[str]:
    """Rosdep keys / package names of the non-stdlib imports, minus the explained ones."""
    third_party = {m for m in imported
                   if m not in sys.stdlib_module_names and m not in ('__future__', package)}
    return {ROSDEP.get(m, m) for m in third_party} - set(UNDECLARED.get(package, {}))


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
    needed = _needed(package, set().union(*(_imports(p) for p in runtime)))
    assert sorted(needed - declared) == [], f'{package}: imported but not in package.xml'
    # A package's test helpers (testing.py) may also use its test_depends.
    helpers = [p for p in _sources(package) if p.name == 'testing.py']
    for_tests = _needed(package, set().union(set(), *(_imports(p) for p in helpers)))
    missing = for_tests - declared - _depends(package, 'test_depend')
    assert sorted(missing) == [], f'{package}: testing.py imports undeclared modules'
    text = '\n'.join(p.read_text() for p in _sources(package))
    unused = {d for d in declared - needed
              if f"'{d}/msg/" not in text and f"'{d}." not in text}
    assert sorted(unused) == [], f'{package}: exec_depend never imported'


@pytest.mark.parametrize('package', sorted(UNDECLARED))
def test_undeclared_imports_are_explained_in_package_xml(package):
    xml = (SRC / package / 'package.xml').read_text()
    for module in UNDECLARED[package]:
        assert module in xml, f'{package}/package.xml: no comment on {module}'
