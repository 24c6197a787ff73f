"""numpy's transcendental loops round like math (the batched engine's precondition)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pytest

from balancebot_sim import numerics


@pytest.mark.parametrize(('environ', 'modules', 'pinned'), [
    ({'OPENBLAS_CORETYPE': 'Zen'}, {}, True),
    ({'OPENBLAS_CORETYPE': 'Zen'}, {'numpy': object()}, False),       # too late: numpy is in
    ({'OPENBLAS_CORETYPE': 'Zen', 'NPY_DISABLE_CPU_FEATURES': 'AVX512F'}, {}, False),  # user's
    ({'OPENBLAS_CORETYPE': 'Zen', 'NPY_ENABLE_CPU_FEATURES': 'AVX2'}, {}, False),  # both: error
])
def test_pin_sets_the_variable_only_when_it_can_and_may(environ, modules, pinned):
    before = dict(environ)
    assert numerics.pin_numpy_dispatch(environ, modules) is pinned
    if pinned:
        assert environ == {'NPY_DISABLE_CPU_FEATURES': 'X86_V4', 'OPENBLAS_CORETYPE': 'Zen'}
    else:
        assert environ == before


@pytest.mark.parametrize(('flags', 'avx2'), [
    ('flags\t\t: fpu sse2 avx avx2 fma avx512f\n', True),
    ('flags\t\t: fpu sse2 avx\n', False),
])
def test_avx2_is_read_from_cpuinfo(flags, avx2, tmp_path):
    cpuinfo = tmp_path / 'cpuinfo'
    cpuinfo.write_text('processor\t: 0\n' + flags, encoding='ascii')
    assert numerics.cpu_has_avx2(str(cpuinfo)) is avx2
    assert numerics.cpu_has_avx2(str(tmp_path / 'missing')) is False


@pytest.mark.parametrize('avx2', [True, False])
def test_blas_core_type_is_pinned_on_avx2_cpus_only(avx2, monkeypatch):
    monkeypatch.setattr(numerics, 'cpu_has_avx2', lambda: avx2)
    environ: dict[str, str] = {'NPY_DISABLE_CPU_FEATURES': ''}
    numerics.pin_numpy_dispatch(environ, {})
    assert environ.get('OPENBLAS_CORETYPE') == ('Haswell' if avx2 else None)
    assert environ['NPY_DISABLE_CPU_FEATURES'] == ''            # the user's numpy choice stays


def test_numpy_matches_math_in_this_process():
    """The test session pins the dispatch (conftest.py): the batched engine tests rely on it."""
    assert numerics.math_mismatches() == [], (
        'numpy and math disagree here although NPY_DISABLE_CPU_FEATURES='
        f'{os.environ.get("NPY_DISABLE_CPU_FEATURES")!r}: batched and scalar episodes diverge')


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    for name in ('NPY_DISABLE_CPU_FEATURES', 'NPY_ENABLE_CPU_FEATURES', 'OPENBLAS_CORETYPE'):
        env.pop(name, None)
    return env


@pytest.mark.parametrize('module', ['balancebot_tuner.tune', 'balancebot_tuner.evaluate',
                                    'balancebot_control.lqr', 'balancebot_bringup.demo'])
def test_every_package_pins_before_its_modules_import_numpy(module):
    """``python -m balancebot_tuner.tune`` etc.: the package __init__ pins before numpy loads."""
    code = (f'import os, importlib; importlib.import_module({module!r})\n'
            'from balancebot_sim.numerics import math_mismatches\n'
            'print(os.environ["NPY_DISABLE_CPU_FEATURES"], math_mismatches())\n')
    out = subprocess.run([sys.executable, '-c', code], env=_child_env(), capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out == ['X86_V4', '[]']


def test_importing_balancebot_sim_first_pins_a_fresh_process():
    """A CLI started without tools/ros_env.sh: the package import sets the variable in time."""
    code = ('import os, balancebot_sim, numpy\n'
            'from balancebot_sim.numerics import math_mismatches\n'
            'print(os.environ["NPY_DISABLE_CPU_FEATURES"], math_mismatches())\n')
    out = subprocess.run([sys.executable, '-c', code], env=_child_env(), capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out == ['X86_V4', '[]']


def test_warning_is_raised_once_when_the_probe_fails(monkeypatch):
    monkeypatch.setattr(numerics, '_checked', None)
    monkeypatch.setattr(numerics, 'math_mismatches', lambda: ['exp'])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        assert numerics.warn_if_numpy_differs() == ['exp']
        assert numerics.warn_if_numpy_differs() == ['exp']
    assert len(caught) == 1
    assert 'NPY_DISABLE_CPU_FEATURES=X86_V4' in str(caught[0].message)
    monkeypatch.setattr(numerics, '_checked', None)
    monkeypatch.setattr(numerics, 'math_mismatches', list)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert numerics.warn_if_numpy_differs() == []
