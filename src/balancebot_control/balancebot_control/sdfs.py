"""Simplified Decomposed Fuzzy System (SDFS): the zero-order TSK core of one DFLC branch.

Paper Sections 3.3-3.5. A branch has ``n`` normalized inputs ``z in [0, 1]^n`` (eq 5, see
:mod:`balancebot_control.normalization`), each partitioned into ``N_s`` asymmetric Gaussian sets
(eq 6). The SDFS groups the same-rank sets of all inputs into ``N_s`` component systems (rules):

* firing ``f_k = prod_i mu_ik(z_i)`` (eq 7), normalized ``fbar_k = f_k / sum_l f_l`` (eq 8);
* output ``y = sum_k fbar_k w_k`` (eq 9; the paper's denominator ``sum_k fbar_k`` is 1).

``y`` is the unscaled branch output; the branch (:class:`balancebot_control.learning.FuzzyBranch`)
multiplies it by an output gain and saturates it. :meth:`Learner.output_and_gradients` returns the
exact partial derivatives ``dy/dphi`` used by the adaptation laws (11)-(14):

* ``dy/dw_k = fbar_k``                                                     (11)
* ``dy/dc_ik = fbar_k (w_k - y) (z_i - c_ik) / sigma_ik^2``                  (12)
* ``dy/dsigmaL_ik = fbar_k (w_k - y) (z_i - c_ik)^2 / sigmaL_ik^3`` if ``z_i < c_ik`` else 0 (13)
* ``dy/dsigmaR_ik`` likewise, only if ``z_i > c_ik``                          (14)

where ``sigma_ik`` is the spread of the active side. The projection ``Pi_Omega`` (eq 21) keeps
spreads in ``[sigma_min, sigma_max]``, centres in ``[0, 1]`` and ``|w| <= w_max``.

Naming: the paper calls the left spread sigma-bar and the right one sigma-underbar; here they are
``sigma_left`` (used for ``z < c``) and ``sigma_right`` (``z > c``).
"""

from __future__ import annotations

import functools
import math
import struct
import types

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Which learning rate (eta_w, eta_c or eta_sigma) adapts each parameter group.
ETA_GROUPS = ('w', 'c', 'sigma')
#: Instance attributes rebuilt by ``_pack`` (not pickled): the flat buffer, its views and the
#: specialized hot path bound to them.
_DERIVED = ('_flat', '_grad', '_grad_views', '_flat_buffer', '_flat_struct', 'step2')


class SDFSError(ValueError):
    """A fuzzy-system structure, parameter or input is invalid."""


def asymmetric_gaussian(z: ArrayLike, c: ArrayLike, sigma_left: ArrayLike,
                        sigma_right: ArrayLike) -> NDArray[np.float64]:
    """Asymmetric Gaussian membership grade (eq 6); broadcasts over all arguments.

    ``exp(-(z - c)^2 / (2 sigma_left^2))`` for ``z < c``, 1 at ``z = c``, and the same with
    ``sigma_right`` for ``z > c``. Inputs are normalized (dimensionless); spreads must be > 0.
    """
    zz = np.asarray(z, dtype=float)
    d = zz - np.asarray(c, dtype=float)
    s = np.where(d < 0.0, np.asarray(sigma_left, dtype=float),
                 np.asarray(sigma_right, dtype=float))
    return np.exp(-0.5 * (d / s) ** 2)


def default_centres(n_sets: int) -> NDArray[np.float64]:
    """``N_s`` equally spaced centres on ``[0, 1]`` (0, 0.5, 1 for ``N_s = 3``)."""
    return np.linspace(0.0, 1.0, n_sets)


def default_spread(n_sets: int) -> float:
    """Spread at which neighbouring default sets cross at grade 0.5: ``h / (2 sqrt(2 ln 2))``.

    ``h = 1 / (N_s - 1)`` is the centre spacing (0.2123 for ``N_s = 3``). The paper gives no
    initial spread; this choice is ours (docs/dflc.md, Deviations).
    """
    return (1.0 / (n_sets - 1)) / (2.0 * math.sqrt(2.0 * math.log(2.0)))


class Learner:
    """Common parameter handling of the gradient-adapted fuzzy approximators (SDFS, T1FNN, FCMAC).

    Subclasses fill ``self.params`` (name -> float array) and ``self.groups`` (name -> one of
    :data:`ETA_GROUPS`) and implement :meth:`output_and_gradients`. Parameter bounds of the
    projection ``Pi_Omega`` (eq 21) are ``|w| <= w_max``, centres in ``[0, 1]``, spreads in
    ``[sigma_min, sigma_max]``.
    """

    kind = 'learner'

    def __init__(self, n_inputs: int, n_sets: int, *, w_max: float, sigma_min: float,
                 sigma_max: float) -> None:
        if int(n_inputs) != n_inputs or n_inputs < 1:
            msg = f'{self.kind}: n_inputs must be an integer >= 1, got {n_inputs!r}'
            raise SDFSError(msg)
        if int(n_sets) != n_sets or n_sets < 2:
            msg = f'{self.kind}: n_sets (N_s) must be an integer >= 2, got {n_sets!r}'
            raise SDFSError(msg)
        if not (math.isfinite(w_max) and w_max > 0.0):
            msg = f'{self.kind}: w_max must be finite and > 0, got {w_max!r}'
            raise SDFSError(msg)
        if not (math.isfinite(sigma_min) and 0.0 < sigma_min < sigma_max
                and math.isfinite(sigma_max)):
            msg = (f'{self.kind}: spreads need 0 < sigma_min < sigma_max (finite), got '
                   f'sigma_min={sigma_min!r}, sigma_max={sigma_max!r}')
            raise SDFSError(msg)
        self.n_inputs = int(n_inputs)
        self.n_sets = int(n_sets)
        self.w_max = float(w_max)
        self.sigma_min = float(sigma_min)
        self.sigma_max = float(sigma_max)
        self.params: dict[str, NDArray[np.float64]] = {}
        self.groups: dict[str, str] = {}

    def _pack(self) -> None:
        """Store all parameters in one flat array (``params`` become views) for the hot path.

        One ``np.clip`` then projects everything and one fused multiply-add applies an update;
        at these sizes the number of numpy calls, not the arithmetic, sets the cost.
        """
        self._flat = np.concatenate([self.params[k].ravel() for k in self.groups])
        self._grad = np.zeros_like(self._flat)
        views, grads, i = {}, {}, 0
        for k in self.groups:
            shape = self.params[k].shape
            n = self.params[k].size
            views[k] = self._flat[i:i + n].reshape(shape)
            grads[k] = self._grad[i:i + n].reshape(shape)
            i += n
        self.params = views
        self._grad_views = grads
        self._lower, self._upper = self.vector_bounds()
        self._group_index = {g: np.concatenate(
            [np.full(self.params[k].size, self.groups[k] == g) for k in self.groups])
            for g in ETA_GROUPS}
        # pure-float paths write their updated list back through the buffer (about half the
        # cost of ``self._flat[:] = values``); ``_flat`` is never reallocated
        self._flat_buffer = memoryview(self._flat)
        self._flat_struct = struct.Struct(f'{self._flat.size}d')

    def __getstate__(self) -> dict:
        """Pickle/deepcopy: plain parameter arrays; :meth:`__setstate__` re-packs them."""
        state = {k: v for k, v in self.__dict__.items()
                 if k not in _DERIVED}
        state['params'] = {k: v.copy() for k, v in self.params.items()}
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore and re-pack (``params`` views of one ``_flat`` again)."""
        self.__dict__.update(state)
        self._pack()

    def _store(self, values: list[float]) -> None:
        """``self._flat[:] = values`` for a list of ``_flat.size`` floats (the hot paths)."""
        self._flat_struct.pack_into(self._flat_buffer, 0, *values)

    def eta_vector(self, eta_by_group: dict[str, float]) -> NDArray[np.float64]:
        """Per-parameter learning rates (flat order) from ``{'w': ., 'c': ., 'sigma': .}``."""
        out = np.zeros_like(self._flat)
        for g, mask in self._group_index.items():
            out[mask] = eta_by_group.get(g, 0.0)
        return out

    def gradient_step(self, z: ArrayLike, scaled_eta: NDArray[np.float64]) -> float:
        """Hot path: ``y`` at ``z``, then ``phi <- Pi_Omega[phi + scaled_eta * dy/dphi]``.

        ``scaled_eta`` is the flat vector ``eta_phi * (-dE/du) * G`` (see FuzzyBranch.step).
        """
        y, grads = self.output_and_gradients(z)
        for k, g in grads.items():
            self._grad_views[k][...] = g
        flat = self._flat
        flat += scaled_eta * self._grad
        np.clip(flat, self._lower, self._upper, out=flat)
        return y

    def step_floats(self, z: list[float], rate_w: float, rate_c: float,
                    rate_sigma: float) -> float:
        """Pure-float hot path of :meth:`gradient_step` with one rate per group (same result).

        ``rate_g = eta_g * (-dE/du) * G``; subclasses override this with scalar loops, which at
        these sizes (3-18 rules) are several times faster than numpy (bench/controllers.py).
        """
        scaled = self.eta_vector({'w': rate_w, 'c': rate_c, 'sigma': rate_sigma})
        return self.gradient_step(np.array(z), scaled)

    def step2(self, z0: float, z1: float, rate_w: float, rate_c: float,
              rate_sigma: float) -> float:
        """:meth:`step_floats` for a two-input learner (the branches' call; SDFS specializes)."""
        return self.step_floats([z0, z1], rate_w, rate_c, rate_sigma)

    def output_floats(self, z: list[float]) -> float:
        """Pure-float :meth:`output` (default: the numpy path)."""
        return self.output(np.array(z))

    # -- structure ---------------------------------------------------------------------------
    @property
    def n_rules(self) -> int:
        """Number of rules (component systems / hypercubes) evaluated per step."""
        return int(self.params['w'].size)

    def output(self, z: ArrayLike) -> float:
        """Unscaled output ``y`` for normalized inputs ``z`` (n,)."""
        return self.output_and_gradients(z)[0]

    def output_and_gradients(self, z: ArrayLike) -> tuple[float, dict[str, NDArray[np.float64]]]:
        """Return ``y`` and ``{name: dy/dparam}`` (same shapes as ``params``)."""
        raise NotImplementedError

    # -- parameters --------------------------------------------------------------------------
    def _check_z(self, z: ArrayLike) -> NDArray[np.float64]:
        zz = np.asarray(z, dtype=float).ravel()
        if zz.shape != (self.n_inputs,) or not np.all(np.isfinite(zz)):
            msg = f'{self.kind}: expects {self.n_inputs} finite normalized inputs, got {z!r}'
            raise SDFSError(msg)
        return zz

    def project(self) -> None:
        """Projection ``Pi_Omega`` (eq 21) of every parameter onto its admissible interval."""
        flat = self._flat
        np.clip(flat, self._lower, self._upper, out=flat)

    def bounds_of(self, name: str) -> tuple[float, float]:
        """Admissible interval of parameter ``name`` under ``Pi_Omega``."""
        group = self.groups[name]
        if group == 'w':
            return -self.w_max, self.w_max
        if group == 'c':
            return 0.0, 1.0
        return self.sigma_min, self.sigma_max

    def names(self) -> list[str]:
        """Parameter names in vector order."""
        return list(self.groups)

    def get_vector(self) -> NDArray[np.float64]:
        """All parameters flattened in :meth:`names` order."""
        return np.concatenate([self.params[k].ravel() for k in self.groups])

    def set_vector(self, vector: ArrayLike) -> None:
        """Inverse of :meth:`get_vector` (then projected)."""
        v = np.asarray(vector, dtype=float).ravel()
        total = sum(self.params[k].size for k in self.groups)
        if v.shape != (total,) or not np.all(np.isfinite(v)):
            msg = f'{self.kind}: parameter vector must hold {total} finite values, got {v.shape}'
            raise SDFSError(msg)
        i = 0
        for k in self.groups:
            p = self.params[k]
            p[...] = v[i:i + p.size].reshape(p.shape)
            i += p.size
        self.project()

    def vector_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper bound vectors matching :meth:`get_vector`."""
        lows, highs = [], []
        for k in self.groups:
            lo, hi = self.bounds_of(k)
            lows.append(np.full(self.params[k].size, lo))
            highs.append(np.full(self.params[k].size, hi))
        return np.concatenate(lows), np.concatenate(highs)

    def randomize_consequents(self, rng: np.random.Generator, epsilon: float) -> None:
        """Eq 10: ``w_k(0) ~ U(-epsilon, epsilon)``."""
        self.params['w'][...] = rng.uniform(-epsilon, epsilon, self.params['w'].shape)

    def copy_params(self) -> dict[str, NDArray[np.float64]]:
        """Deep copy of the parameters (for reset and telemetry)."""
        return {k: v.copy() for k, v in self.params.items()}

    def load_params(self, params: dict[str, NDArray[np.float64]]) -> None:
        """Overwrite parameters from a dict produced by :meth:`copy_params`."""
        for k, v in params.items():
            if k not in self.params or np.shape(v) != self.params[k].shape:
                msg = f'{self.kind}: unknown parameter {k!r} or wrong shape {np.shape(v)}'
                raise SDFSError(msg)
            self.params[k][...] = v


class SDFS(Learner):
    """Zero-order TSK SDFS with ``N_s`` same-rank rules and asymmetric Gaussians (eqs 6-9).

    Parameters: ``w`` (N_s,) consequents, ``c``, ``sigma_left``, ``sigma_right`` (n, N_s).
    Initial values: centres :func:`default_centres`, spreads :func:`default_spread` (or the
    given ``sigma0``), consequents zero until :meth:`randomize_consequents` (eq 10) or a prior.
    """

    kind = 'sdfs'

    def __init__(self, n_inputs: int = 2, n_sets: int = 3, *, w_max: float = 10.0,
                 sigma_min: float = 0.05, sigma_max: float = 1.0,
                 sigma0: float | None = None) -> None:
        super().__init__(n_inputs, n_sets, w_max=w_max, sigma_min=sigma_min, sigma_max=sigma_max)
        s0 = default_spread(self.n_sets) if sigma0 is None else float(sigma0)
        if not self.sigma_min <= s0 <= self.sigma_max:
            msg = f'sdfs: sigma0={s0!r} outside [sigma_min, sigma_max]'
            raise SDFSError(msg)
        shape = (self.n_inputs, self.n_sets)
        self.params = {
            'w': np.zeros(self.n_sets),
            'c': np.tile(default_centres(self.n_sets), (self.n_inputs, 1)),
            'sigma_left': np.full(shape, s0),
            'sigma_right': np.full(shape, s0),
        }
        self.groups = {'w': 'w', 'c': 'c', 'sigma_left': 'sigma', 'sigma_right': 'sigma'}
        self._pack()

    def memberships(self, z: ArrayLike) -> NDArray[np.float64]:
        """Grades ``mu_ik`` (n, N_s) of eq 6."""
        zz = self._check_z(z)
        p = self.params
        return asymmetric_gaussian(zz[:, None], p['c'], p['sigma_left'], p['sigma_right'])

    def firing(self, z: ArrayLike) -> NDArray[np.float64]:
        """Normalized firing strengths ``fbar_k`` (N_s,) of eqs 7-8 (log domain, no underflow)."""
        return self._forward(self._check_z(z))[0]

    def _forward(self, zz: NDArray[np.float64]):
        p = self.params
        d = zz[:, None] - p['c']
        left = d < 0.0
        s = np.where(left, p['sigma_left'], p['sigma_right'])
        log_f = -0.5 * np.sum((d / s) ** 2, axis=0)
        f = np.exp(log_f - log_f.max())
        fbar = f / f.sum()
        return fbar, d, s, left

    def output_and_gradients(self, z: ArrayLike) -> tuple[float, dict[str, NDArray[np.float64]]]:
        """``y`` (eq 9) and the partials of (11)-(14); see the module docstring."""
        fbar, d, s, left = self._forward(self._check_z(z))
        w = self.params['w']
        y = float(fbar @ w)
        common = fbar * (w - y)
        s2 = s * s
        g_c = common * d / s2
        g_s = g_c * d / s
        return y, {
            'w': fbar,
            'c': g_c,
            'sigma_left': np.where(left, g_s, 0.0),
            'sigma_right': np.where(d > 0.0, g_s, 0.0),
        }

    def _scan(self, z: list[float], p: list[float]):
        """Scalar forward pass over the flat parameter list ``p`` (layout of ``_pack``)."""
        n_s = self.n_sets
        n = self.n_inputs
        off_c, off_l = n_s, n_s + n * n_s
        off_r = off_l + n * n_s
        log_f = [0.0] * n_s
        ds = []
        for i in range(n):
            zi = z[i]
            base = i * n_s
            for k in range(n_s):
                j = base + k
                d = zi - p[off_c + j]
                s = p[off_l + j] if d < 0.0 else p[off_r + j]
                r = d / s
                log_f[k] -= 0.5 * r * r
                ds.append((d, s))
        top = max(log_f)
        f = [math.exp(v - top) for v in log_f]
        total = sum(f)
        fbar = [v / total for v in f]
        y = 0.0
        for k in range(n_s):
            y += fbar[k] * p[k]
        return y, fbar, ds

    def output_floats(self, z: list[float]) -> float:
        """Pure-float output (eqs 6-9)."""
        return self._scan(z, self._flat.tolist())[0]

    def step_floats(self, z: list[float], rate_w: float, rate_c: float,
                    rate_sigma: float) -> float:
        """Pure-float eqs 6-9 then (11)-(14) and ``Pi_Omega``; returns ``y`` before the update.

        Two inputs (every DFLC branch): :meth:`step2`; otherwise the numpy path (same result).
        """
        if self.n_inputs == 2:
            return self.step2(z[0], z[1], rate_w, rate_c, rate_sigma)
        return super().step_floats(z, rate_w, rate_c, rate_sigma)

    def _pack(self) -> None:
        """Flat parameter buffer (:meth:`Learner._pack`), then bind the unrolled :meth:`step2`."""
        super()._pack()
        if self.n_inputs == 2:
            self.step2 = types.MethodType(_unrolled_step2(self.n_sets), self)

    def step2(self, z0: float, z1: float, rate_w: float, rate_c: float,
              rate_sigma: float) -> float:
        """:meth:`step_floats` for two inputs, one pass over the ``N_s`` rules (the hot path).

        Rule ``k`` multiplies set ``k`` of each input, so its log firing
        ``-0.5 r0^2 - 0.5 r1^2`` (``r = (z - c) / sigma_side``, eqs 6-7), its normalized firing
        (eq 8), and then its consequent, centres and active-side spreads (11)-(14, 21) are
        handled together; the arithmetic is that of the numpy path (module docstring).

        A two-input SDFS replaces this method per instance by the code of
        :func:`_step2_source` for its ``N_s`` (straight-line, parameters in local variables);
        this one only remains for other input counts, and refuses them.
        """
        msg = f'sdfs: step2 needs a two-input SDFS, this one has {self.n_inputs} inputs'
        raise SDFSError(msg)


def _step2_source(n_sets: int) -> str:
    """Source of :meth:`SDFS.step2` unrolled over ``n_sets`` rules of two inputs.

    Local ``w{k}``, ``c{i}_{k}``, ``l{i}_{k}``, ``r{i}_{k}`` hold the consequent, centre, left and
    right spread of set ``k`` of input ``i`` (the ``_pack`` layout, read with one ``tolist`` and
    written back with one ``pack_into``). Per rule, in this order: ``d = z - c``, the active
    spread (left if ``d < 0``), ``q = d / sigma``, the log firing ``-0.5 q0 q0 - 0.5 q1 q1``
    (eqs 6-7); the largest log firing (the first one on ties, as ``max``), ``f = exp(v - top)``,
    their sum left to right (Python 3.11's ``sum``), ``fbar = f / total`` (eq 8) and
    ``y = 0.0 + fbar_0 w_0 + ...`` (eq 9). Then per rule the updates (11)-(14) with the
    projection (21): ``w``, and for each input with ``d != 0`` its centre and active spread.
    """
    ks = range(n_sets)
    names = ([f'w{k}' for k in ks]
             + [f'{p}{i}_{k}' for p in 'clr' for i in (0, 1) for k in ks])
    state = ', '.join(names)
    lines = ['def step2(self, z0, z1, rate_w, rate_c, rate_sigma):',
             f'    ({state},) = self._flat.tolist()',
             '    w_max = self.w_max',
             '    s_min = self.sigma_min',
             '    s_max = self.sigma_max']
    for k in ks:
        for i in (0, 1):
            lines += [f'    d{i}_{k} = z{i} - c{i}_{k}',
                      f'    s{i}_{k} = l{i}_{k} if d{i}_{k} < 0.0 else r{i}_{k}',
                      f'    q{i} = d{i}_{k} / s{i}_{k}']
        lines.append(f'    v{k} = -0.5 * q0 * q0 - 0.5 * q1 * q1')
    lines.append('    top = v0')
    lines += [f'    if v{k} > top:\n        top = v{k}' for k in ks[1:]]
    lines += [f'    f{k} = exp(v{k} - top)' for k in ks]
    lines.append('    total = ' + ' + '.join(f'f{k}' for k in ks))
    lines += [f'    fb{k} = f{k} / total' for k in ks]
    lines.append('    y = 0.0 + ' + ' + '.join(f'fb{k} * w{k}' for k in ks))
    for k in ks:
        lines += [f'    common = fb{k} * (w{k} - y)',
                  f'    w = w{k} + rate_w * fb{k}',
                  f'    w{k} = w_max if w > w_max else -w_max if w < -w_max else w']
        for i in (0, 1):
            d, s = f'd{i}_{k}', f's{i}_{k}'
            lines += [f'    if {d} != 0.0:',
                      f'        g = common * {d} / ({s} * {s})',
                      f'        c = c{i}_{k} + rate_c * g',
                      f'        c{i}_{k} = 0.0 if c < 0.0 else 1.0 if c > 1.0 else c',
                      f'        s = {s} + rate_sigma * g * {d} / {s}',
                      '        s = s_min if s < s_min else s_max if s > s_max else s',
                      f'        if {d} < 0.0:',
                      f'            l{i}_{k} = s',
                      '        else:',
                      f'            r{i}_{k} = s']
    lines += [f'    self._flat_struct.pack_into(self._flat_buffer, 0, {state})',
              '    return y']
    return '\n'.join(lines) + '\n'


@functools.cache
def _unrolled_step2(n_sets: int):
    """The function compiled from :func:`_step2_source` (one per ``N_s``)."""
    namespace = {'exp': math.exp}
    exec(compile(_step2_source(n_sets), f'<sdfs step2, N_s={n_sets}>', 'exec'), namespace)
    return namespace['step2']
