"""The unrolled SDFS hot path (``SDFS.step2``, issue #12 item 4) is the loop it replaced, bitwise.

``_loop_step2`` below is ``SDFS.step2`` as it was at commit 8d2bb3c (one pass over the rules
with the flat indices of each rule's sets); the generated straight-line code must give the same
``y`` and the same parameter bytes (signs of zero included) for every ``N_s``, also at exact
centres (``d = 0``: no centre/spread update), with every projection bound active and with
non-finite rates. The controller-level hash pins whole scalar runs of the DFLC controllers to the
same commit (the runs of bench-like observations plus saturating, exactly-zero and driven
samples); like test_sim_golden.py it assumes this project's reference machine (glibc libm).
"""

from __future__ import annotations

import copy
import hashlib
import math
import pickle
import struct

import numpy as np
import pytest
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.registry import make_controller
from balancebot_control.sdfs import SDFS, SDFSError
from balancebot_sim.scenario import load_scenario


def _loop_step2(sdfs, z0, z1, rates):
    """``SDFS.step2`` at 8d2bb3c: the reference of the unrolled code."""
    rate_w, rate_c, rate_sigma = rates
    n_s, block = sdfs.n_sets, 2 * sdfs.n_sets
    rule_index = [
        [j for i in range(2) for j in (n_s + i * n_s + k, n_s + block + i * n_s + k,
                                       n_s + 2 * block + i * n_s + k)]
        for k in range(n_s)]
    p = sdfs._flat.tolist()
    log_fs = []
    sides = []
    for jc0, jl0, jr0, jc1, jl1, jr1 in rule_index:
        d0 = z0 - p[jc0]
        j0 = jl0 if d0 < 0.0 else jr0
        s0 = p[j0]
        d1 = z1 - p[jc1]
        j1 = jl1 if d1 < 0.0 else jr1
        s1 = p[j1]
        r0 = d0 / s0
        r1 = d1 / s1
        log_fs.append(-0.5 * r0 * r0 - 0.5 * r1 * r1)
        sides.append((d0, j0, s0, d1, j1, s1))
    top = max(log_fs)
    f = [math.exp(v - top) for v in log_fs]
    total = sum(f)
    y = 0.0
    fbar = []
    for k in range(n_s):
        fb = f[k] / total
        fbar.append(fb)
        y += fb * p[k]
    w_max, s_min, s_max = sdfs.w_max, sdfs.sigma_min, sdfs.sigma_max
    for k, (jc0, _, _, jc1, _, _) in enumerate(rule_index):
        fb = fbar[k]
        d0, j0, s0, d1, j1, s1 = sides[k]
        w_k = p[k]
        common = fb * (w_k - y)
        w = w_k + rate_w * fb
        p[k] = w_max if w > w_max else -w_max if w < -w_max else w
        for d, jc, j, s_old in ((d0, jc0, j0, s0), (d1, jc1, j1, s1)):
            if d != 0.0:
                g = common * d / (s_old * s_old)
                c = p[jc] + rate_c * g
                p[jc] = 0.0 if c < 0.0 else 1.0 if c > 1.0 else c
                s = s_old + rate_sigma * g * d / s_old
                p[j] = s_min if s < s_min else s_max if s > s_max else s
    sdfs._flat[:] = p
    return y


def _bits(values) -> bytes:
    return struct.pack(f'{len(values)}d', *values)


def _random_pair(n_sets, rng):
    fast = SDFS(2, n_sets, w_max=3.0, sigma_min=0.05, sigma_max=0.6)
    fast.params['w'][...] = rng.uniform(-3.0, 3.0, n_sets)
    fast.params['c'][...] = np.sort(rng.uniform(0.0, 1.0, (2, n_sets)), axis=1)
    fast.params['c'][0, 0] = -0.0                       # a centre of negative zero
    for key in ('sigma_left', 'sigma_right'):
        fast.params[key][...] = rng.uniform(0.05, 0.6, (2, n_sets))
    ref = copy.deepcopy(fast)
    return fast, ref


@pytest.mark.parametrize('n_sets', [2, 3, 4, 7])
@pytest.mark.parametrize('seed', range(3))
def test_unrolled_step2_is_the_loop_bit_for_bit(n_sets, seed):
    rng = np.random.default_rng(seed)
    fast, ref = _random_pair(n_sets, rng)
    assert fast.step2.__func__ is not SDFS.step2          # the generated code is in use
    for k in range(600):
        z = rng.uniform(-0.2, 1.2, 2).clip(0.0, 1.0)
        if k % 5 == 0:                                   # exactly at a centre: d = 0
            z[k % 2] = ref.params['c'][k % 2, k % n_sets]
        if k % 11 == 0:
            z[:] = -0.0
        scale = rng.normal(0.0, 1.0) * (1e3 if k % 7 == 0 else 1.0)   # 1e3: every bound
        rates = (2e-2 * scale, 5e-3 * scale, 1e-3 * scale)
        y_ref = _loop_step2(ref, float(z[0]), float(z[1]), rates)
        y = fast.step2(float(z[0]), float(z[1]), *rates)
        assert _bits([y]) == _bits([y_ref]), k
        assert fast._flat.tobytes() == ref._flat.tobytes(), k
    # non-finite rates (an infinite input error) poison the same parameters the same way
    for rates in ((math.inf, 0.0, -math.inf), (math.nan, 1.0, 0.0)):
        y_ref = _loop_step2(ref, 0.3, 0.7, rates)
        y = fast.step2(0.3, 0.7, *rates)
        assert _bits([y]) == _bits([y_ref])
        assert fast._flat.tobytes() == ref._flat.tobytes()


def test_step_floats_and_copies_use_their_own_parameters():
    rng = np.random.default_rng(5)
    fast, ref = _random_pair(3, rng)
    clones = [copy.deepcopy(fast), pickle.loads(pickle.dumps(fast)), copy.copy(fast)]
    for clone in clones:
        assert clone.step2.__self__ is clone
    y = fast.step_floats([0.25, 0.8], 1e-2, 1e-3, 1e-4)
    assert y == _loop_step2(ref, 0.25, 0.8, (1e-2, 1e-3, 1e-4))
    assert fast._flat.tobytes() == ref._flat.tobytes()
    for clone in clones:                                 # untouched by the original's step
        assert clone._flat.tobytes() != fast._flat.tobytes()
        assert clone.step2(0.25, 0.8, 1e-2, 1e-3, 1e-4) == y
        assert clone._flat.tobytes() == fast._flat.tobytes()
    assert fast.params['w'].base is not None             # params are still views of _flat


def test_step2_refuses_other_input_counts():
    with pytest.raises(SDFSError, match='two-input SDFS, this one has 3 inputs'):
        SDFS(3, 3).step2(0.1, 0.2, 1e-3, 1e-4, 1e-5)


#: sha256 of :func:`_controller_run_hash` at commit 8d2bb3c (before the unrolled hot path),
#: whose default prior weights the run keeps (:data:`PRIOR_AT_GOLDEN`).
CONTROLLER_RUN_GOLDEN = '0c42079236f4ed5152b699865ea1df2177622932de6b1e6f1ac597eece699863'
PRIOR_AT_GOLDEN = {'prior_q': [3.0, 30.0, 1000.0, 3.0], 'prior_r': 1.0}
#: and the mjaya-dflc learning rates shipped then (the fair tuning of 2026-12-18).
ETA_AT_GOLDEN = {'eta_w': 0.0065487605743239094, 'eta_c': 0.0001, 'eta_sigma': 1.0e-05}


def _controller_run_hash() -> str:
    h = hashlib.sha256()
    sc = load_scenario('case1')
    rng = np.random.default_rng(7)
    for name in ('dflc', 'mjaya-dflc', 'dflc-literal'):
        for opts in ({}, {'position_loop': False}, {'adapt': False}):
            prior = PRIOR_AT_GOLDEN if name != 'dflc-literal' else {}
            eta = ETA_AT_GOLDEN if name == 'mjaya-dflc' else {}
            ctl = make_controller(name, sc, **opts, **prior, **eta)
            ctl.reset(np.random.default_rng(1))
            for k in range(800):
                s = rng.normal(0.0, 1.0, 4) * (0.1, 0.5, 0.1, 1.0)
                if k % 97 == 0:
                    s *= 20.0                            # saturations and clipped inputs
                if k % 89 == 0:
                    s[:] = 0.0
                ref = Reference(x_m=float(rng.normal(0.0, 0.05)),
                                x_dot_mps=float(rng.normal(0.0, 0.1)),
                                x_drive_m=0.01 * k) if k % 3 == 0 else Reference()
                h.update(_bits([ctl.compute(Observation(0.01 * k, *map(float, s)), ref)]))
            for br in (ctl.tilt, ctl.wheel):
                h.update(br.learner._flat.tobytes())
                h.update(_bits([br.last_error, br.last_output, *br.last_inputs]))
    return h.hexdigest()


def test_controller_runs_bit_identical_to_the_loop_version():
    assert _controller_run_hash() == CONTROLLER_RUN_GOLDEN
