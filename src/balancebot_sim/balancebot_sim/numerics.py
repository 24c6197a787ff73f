"""numpy's transcendental loops must round like ``math``: the batched engine's precondition.

The scalar runner and the ROS nodes compute with ``math.exp``/``sin``/``cos``/``atan2`` (the C
library); the batched engine (``balancebot_sim.batch``, ``balancebot_control.batch_*``) with
``np.exp``/``sin``/``cos``/``arctan2`` on arrays. On a CPU with AVX-512 (x86-64-v4), numpy
dispatches its own SIMD ``exp``/``log``/``arctan2`` loops, which differ from the C library by
one unit in the last place for a few per cent of the arguments (measured here: ``np.exp`` on
200 000 values in [-30, 30], 9236 differ). One ulp in an unstable closed loop grows into a
different trajectory (0.29 N*m of torque after 4 s in ``bench/episodes.py``), so "the batched
engine reproduces the scalar runner" would hold on one machine and not on the next.

``NPY_DISABLE_CPU_FEATURES=X86_V4`` (read by numpy once, at its import) makes numpy use the
C library for these functions again, and both engines agree to the bit.
:func:`pin_numpy_dispatch` sets it when numpy is not yet imported and the user set neither numpy
variable; importing ``balancebot_sim`` calls it, ``tools/ros_env.sh`` exports it, the workspace
``conftest.py`` calls it before the tests import numpy. Process-pool and Dask workers started
from such a process inherit it; workers on other machines need it in their environment
(docs/tuning.md, "Dask"). :func:`math_mismatches` probes the functions the batched engine uses
and :func:`warn_if_numpy_differs` (called by the batched simulator) warns once when they differ.
This module must not import numpy at module level.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import MutableMapping
from typing import Any

#: The environment variable numpy reads at import, and the feature group whose SIMD
#: transcendental loops differ from the C library.
DISPATCH_ENV = 'NPY_DISABLE_CPU_FEATURES'
ENABLE_ENV = 'NPY_ENABLE_CPU_FEATURES'
PINNED_FEATURES = 'X86_V4'
#: OpenBLAS (numpy's and scipy's BLAS/LAPACK) picks its kernels by CPU at load: on an AVX-512
#: CPU the SkylakeX kernels round the LQR's Riccati solution differently from the Haswell ones
#: (measured: the golden episode hashes and the fair-tuning reference changed), so x86-64 CPUs
#: with AVX2 get the Haswell kernels unless the user chose a core type.
BLAS_CORETYPE_ENV = 'OPENBLAS_CORETYPE'
PINNED_BLAS_CORETYPE = 'Haswell'

_checked: list[str] | None = None


def pin_numpy_dispatch(environ: MutableMapping[str, str] | None = None,
                       modules: dict[str, Any] | None = None) -> bool:
    """Set ``NPY_DISABLE_CPU_FEATURES=X86_V4`` unless numpy is imported or either variable is set.

    Also ``OPENBLAS_CORETYPE=Haswell`` on an AVX2 CPU unless set (:data:`BLAS_CORETYPE_ENV`).
    Returns True when it set the numpy variable. Harmless on machines without AVX-512 or on other
    architectures (numpy ignores a group the machine does not have).
    """
    env = os.environ if environ is None else environ
    mods = sys.modules if modules is None else modules
    if 'numpy' in mods:
        return False
    if BLAS_CORETYPE_ENV not in env and cpu_has_avx2():
        env[BLAS_CORETYPE_ENV] = PINNED_BLAS_CORETYPE
    if DISPATCH_ENV in env or ENABLE_ENV in env:
        return False
    env[DISPATCH_ENV] = PINNED_FEATURES
    return True


def cpu_has_avx2(cpuinfo: str = '/proc/cpuinfo') -> bool:
    """True on a Linux x86-64 CPU that reports ``avx2`` (where OpenBLAS's Haswell kernels run)."""
    try:
        with open(cpuinfo, encoding='ascii', errors='replace') as f:
            for line in f:
                if line.startswith('flags'):
                    return 'avx2' in line.split()
    except OSError:
        return False
    return False


def math_mismatches(samples: int = 4096) -> list[str]:
    """Names of the numpy functions the batched engine uses that differ from ``math`` here.

    Deterministic probe: ``samples`` arguments spread over the ranges the engine sees
    (exp of log-memberships down to -60, angles to +-40 rad, atan2 of accelerometer pairs).
    """
    import numpy as np

    k = np.arange(samples, dtype=np.float64)
    frac = (k * 0.6180339887498949) % 1.0          # a fixed low-discrepancy sequence in [0, 1)
    exp_x = -60.0 + 70.0 * frac
    ang = -40.0 + 80.0 * frac
    fy = -20.0 + 40.0 * frac
    fx = -20.0 + 40.0 * ((k * 0.7548776662466927) % 1.0)
    out = []
    probes = (('exp', np.exp(exp_x), [math.exp(v) for v in exp_x.tolist()]),
              ('sin', np.sin(ang), [math.sin(v) for v in ang.tolist()]),
              ('cos', np.cos(ang), [math.cos(v) for v in ang.tolist()]),
              ('arctan2', np.arctan2(fy, fx),
               [math.atan2(a, b) for a, b in zip(fy.tolist(), fx.tolist(), strict=True)]))
    for name, got, want in probes:
        if not np.array_equal(got, np.asarray(want)):
            out.append(name)
    return out


def warn_if_numpy_differs() -> list[str]:
    """Probe once per process (:func:`math_mismatches`) and warn if it finds a difference.

    Returns the names (the probe's result, cached: numpy's dispatch cannot change after import).
    """
    global _checked  # one probe and one warning per process
    if _checked is not None:
        return list(_checked)
    bad = _checked = math_mismatches()
    if bad:
        warnings.warn(
            f'numpy {", ".join(bad)} round differently from math on this CPU (AVX-512 loops): '
            'batched episodes will not reproduce the scalar runner. Start the process with '
            f'{DISPATCH_ENV}={PINNED_FEATURES} (tools/ros_env.sh does; importing balancebot_sim '
            'before numpy does too).', RuntimeWarning, stacklevel=2)
    return bad
