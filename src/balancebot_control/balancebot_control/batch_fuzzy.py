"""Batched fuzzy controllers: B :class:`~.learning.FuzzyController` rows stepped as arrays.

Row ``b`` reproduces the scalar controller it was copied from (DFLC/SDFS, T1FNN, FCMAC): input
normalization (eq 5), firing and output (eqs 6-9), the adaptation laws (11)-(14) with the
projection (eq 21), the branch saturation, the lean reference (position loop, eq 18's
``theta_ref,k``) and the fusion (eq 4) with its fall latch, with the same floating-point
operations in the same order as the scalar pure-float path (tested in test_batch_control*.py).

Layout: every per-row quantity is an array whose LAST axis is the row (``(B,)``, ``(P, B)``),
so that sums over rules run over the leading axis, in the scalar path's order. A learner's
parameters are one ``(P, B)`` array in the scalar flat layout (``Learner._flat``: ``w``, then
``c``, then the spreads); the SDFS and the grid networks (T1FNN, FCMAC) are one batched class:
both are "sets" (one Gaussian per input, centre and spread(s)) and "rules" (one consequent, the
product of one set per input); an SDFS rule ``k`` multiplies the ``k``-th set of every input,
with asymmetric spreads; a grid rule multiplies its grid cell's sets, with symmetric spreads.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from balancebot_control.batch_control import BatchControlError, RowBatch, clip
from balancebot_control.fcmac import FCMAC
from balancebot_control.fusion import TorqueFusion
from balancebot_control.learning import FuzzyBranch, FuzzyController, LeanReference
from balancebot_control.sdfs import SDFS, Learner
from balancebot_control.t1fnn import T1FNN, GridFuzzyNetwork

Array = NDArray[np.float64]


def _rows(values: Sequence[float]) -> Array:
    return np.array(values, dtype=float)


def _structure(learner: Learner) -> tuple[Any, ...]:
    return (type(learner), learner.n_inputs, learner.n_sets,
            getattr(learner, 'n_layers', 1), learner._flat.size)


class BatchLearner(RowBatch):
    """SDFS or grid network (T1FNN/FCMAC) of B rows; parameters ``(P, B)`` (module doc)."""

    def __init__(self, learners: Sequence[Learner]) -> None:
        first = learners[0]
        kinds = {_structure(learner) for learner in learners}
        if len(kinds) > 1:
            msg = f'a batch mixes learner structures {sorted(map(str, kinds))}'
            raise BatchControlError(msg)
        n, n_s = first.n_inputs, first.n_sets
        if isinstance(first, SDFS):
            self.asymmetric = True
            n_rules = n_s
            members = [[i * n_s + k for i in range(n)] for k in range(n_s)]
        elif isinstance(first, GridFuzzyNetwork):
            self.asymmetric = False
            n_rules = first._n_w
            members = [list(m) for m in first._rule_members]
        else:
            msg = f'no batched version of learner {type(first).__name__}'
            raise BatchControlError(msg)
        n_sets_total = first.params['c'].size
        self.n_inputs = n
        self.n_rules = n_rules
        self.n_sets_total = n_sets_total
        #: set j -> its input (row of z); rule r -> its set for input i: ``members[i][r]``
        self._set_input = np.arange(n_sets_total) // n_s % n
        self._members = np.array(members, dtype=np.intp).T            # (n, R)
        # set j -> the rules using it, in increasing rule order (the scalar accumulation order)
        users = [[r for r in range(n_rules) if j in members[r]] for j in range(n_sets_total)]
        if len({len(u) for u in users}) != 1:
            msg = 'batched learner needs every set used by the same number of rules'
            raise BatchControlError(msg)
        self._users = np.array(users, dtype=np.intp).T                # (m, S)
        self.flat = np.stack([learner._flat for learner in learners], axis=1)  # (P, B)
        self.w_max = _rows([learner.w_max for learner in learners])
        self.sigma_min = _rows([learner.sigma_min for learner in learners])
        self.sigma_max = _rows([learner.sigma_max for learner in learners])
        self._row_arrays = ('flat', 'w_max', 'sigma_min', 'sigma_max')
        self._bind()

    def _bind(self) -> None:
        """Views ``w`` (R, B), ``c`` (S, B), ``sigma_left``/``sigma_right`` (S, B) of ``flat``."""
        r, s = self.n_rules, self.n_sets_total
        self.w = self.flat[:r]
        self.c = self.flat[r:r + s]
        self.sigma_left = self.flat[r + s:r + 2 * s]
        self.sigma_right = self.flat[r + 2 * s:r + 3 * s] if self.asymmetric else self.sigma_left

    def _take(self, idx: NDArray[np.intp]) -> None:
        super()._take(idx)
        self._bind()

    def _forward(self, z: Array) -> tuple[Array, Array, Array, Array, Array]:
        d = z[self._set_input] - self.c                     # (S, B)
        left = d < 0.0
        s = np.where(left, self.sigma_left, self.sigma_right) if self.asymmetric \
            else self.sigma_left
        r = d / s
        log_mu = -0.5 * r * r
        members = self._members
        log_f = log_mu[members[0]]
        for i in range(1, members.shape[0]):
            log_f = log_f + log_mu[members[i]]              # (R, B), scalar order
        f = np.exp(log_f - log_f.max(axis=0))
        fbar = f / np.add.reduce(f, axis=0)
        y = np.add.reduce(fbar * self.w, axis=0)            # (B,)
        return y, fbar, d, s, left

    def output(self, z: Array) -> Array:
        """Unscaled outputs ``y`` (B,) for normalized inputs ``z`` (n, B) (eqs 6-9)."""
        return self._forward(z)[0]

    def step(self, z: Array, rate_w: Array, rate_c: Array, rate_sigma: Array) -> Array:
        """``y`` (B,) at ``z`` (n, B), then ``phi <- Pi_Omega[phi + rate_g dy/dphi]`` (11-14, 21).

        ``rate_g`` (B,) is ``eta_g * (-dE/du) * G`` of each row (0 for a row that does not adapt).
        """
        y, fbar, d, s, left = self._forward(z)
        w = self.w
        common = fbar * (w - y)                             # (R, B)
        users = self._users
        acc = common[users[0]]
        for q in range(1, users.shape[0]):
            acc = acc + common[users[q]]                    # (S, B), rule order
        clip(w + rate_w * fbar, -self.w_max, self.w_max, out=w)
        g = acc * d / (s * s)
        clip(self.c + rate_c * g, 0.0, 1.0, out=self.c)
        s_new = clip(s + rate_sigma * g * d / s, self.sigma_min, self.sigma_max)
        if self.asymmetric:
            np.copyto(self.sigma_left, s_new, where=left)
            np.copyto(self.sigma_right, s_new, where=~left)
        else:
            self.sigma_left[...] = s_new
        return y


class BatchBranch(RowBatch):
    """B rows of one :class:`~.learning.FuzzyBranch` (tilt or wheel: the same class)."""

    def __init__(self, branches: Sequence[FuzzyBranch]) -> None:
        self.name = branches[0].name
        names = {b.name for b in branches}
        if len(names) > 1:
            msg = f'a batched branch mixes branch names {sorted(names)}'
            raise BatchControlError(msg)
        self.learner = BatchLearner([b.learner for b in branches])
        n = self.learner.n_inputs
        # eq 5 per row: z = clip((inputs - lo) * inv, 0, 1), (n, B)
        self.lo = np.array([b.normalizer.offset for b in branches], dtype=float).T.copy()
        self.inv = np.array([b.normalizer.scale for b in branches], dtype=float).T.copy()
        self.error_rate_weight = _rows([b.error_rate_weight if n > 1 else 0.0 for b in branches])
        self.sensitivity = _rows([b.output_sensitivity for b in branches])
        self.gain = _rows([b.output_gain for b in branches])
        self.u_max = _rows([b.u_max for b in branches])
        self.adapt = np.array([bool(b.adapt) for b in branches])
        self.eta = np.array([[b._eta_group[g] for g in ('w', 'c', 'sigma')] for b in branches],
                            dtype=float).T.copy()                                     # (3, B)
        self.last_error = _rows([b.last_error for b in branches])
        self.last_output = _rows([b.last_output for b in branches])
        self._keys = _telemetry_keys(branches[0])
        self._row_arrays = ('lo', 'inv', 'error_rate_weight', 'sensitivity', 'gain', 'u_max',
                            'adapt', 'eta', 'last_error', 'last_output')
        self._children = ('learner',)
        self._any_lambda = bool(np.any(self.error_rate_weight != 0.0))


    def step(self, inputs: Array, reference: Array) -> Array:
        """Branch torques (B,), N*m, from raw ``inputs`` (n, B) and references (B,); adapts."""
        z = clip((inputs - self.lo) * self.inv, 0.0, 1.0)
        e = reference - inputs[0]
        if self._any_lambda:
            lam = self.error_rate_weight
            e = np.where(lam != 0.0, e - lam * inputs[1], e)
        gain = self.gain
        scale = self.sensitivity * e * gain                       # = -dE/du * G
        rates = np.where(self.adapt, self.eta * scale, 0.0)
        y = self.learner.step(z, rates[0], rates[1], rates[2])
        u = clip(gain * y, -self.u_max, self.u_max)
        self.last_error = e
        self.last_output = u
        return u

    def telemetry(self) -> dict[str, Array]:
        """``FuzzyBranch.get_parameters`` keys -> (B,) values."""
        flat = self.learner.flat
        out = {key: flat[i] for key, i in self._keys}
        out[f'{self.name}.e'] = self.last_error
        out[f'{self.name}.u'] = self.last_output
        return out


def _telemetry_keys(branch: FuzzyBranch) -> list[tuple[str, int]]:
    """``(get_parameters key, flat index)`` in the scalar order."""
    keys, i = [], 0
    for key, value in branch.learner.params.items():
        for idx, _ in np.ndenumerate(value):
            keys.append((f'{branch.name}.{key}' + '_'.join(str(j) for j in idx), i))
            i += 1
    return keys


def fuzzy_batchable(controller: FuzzyController) -> bool:
    """True when :class:`BatchFuzzyController` reproduces ``controller`` (exact classes)."""
    return (type(controller.fusion) is TorqueFusion
            and (controller.lean is None or type(controller.lean) is LeanReference)
            and all(type(b) is FuzzyBranch and type(b.learner) in (SDFS, T1FNN, FCMAC)
                    for b in (controller.tilt, controller.wheel)))


class BatchFuzzyController(RowBatch):
    """B rows of :class:`~.learning.FuzzyController`: lean reference, two branches, fusion."""

    def __init__(self, controllers: Sequence[FuzzyController]) -> None:
        self.name = '+'.join(sorted({c.name for c in controllers}))
        self.tilt = BatchBranch([c.tilt for c in controllers])
        self.wheel = BatchBranch([c.wheel for c in controllers])
        leans = [c.lean for c in controllers]
        self.has_lean = np.array([lean is not None for lean in leans])
        self.lean_k_x = _rows([lean.k_x if lean else 0.0 for lean in leans])
        self.lean_k_v = _rows([lean.k_v if lean else 0.0 for lean in leans])
        self.lean_max = _rows([lean.max_rad if lean else 1.0 for lean in leans])
        fusions = [c.fusion for c in controllers]
        self.alpha = _rows([f.alpha for f in fusions])
        self.beta = 1.0 - self.alpha
        self.torque_limit = _rows([f.torque_limit_nm for f in fusions])
        self.fall_cutoff = _rows([f.fall_cutoff_rad for f in fusions])
        self.fallen = np.array([bool(f.fallen) for f in fusions])
        self._row_arrays = ('has_lean', 'lean_k_x', 'lean_k_v', 'lean_max', 'alpha', 'beta',
                            'torque_limit', 'fall_cutoff', 'fallen')
        self._children = ('tilt', 'wheel')

    def compute(self, t_s: Array, obs: Array, x_ref: Array, theta_ref: Array) -> Array:
        """Torques (B,), N*m (module doc); ``t_s`` is unused (the fuzzy laws are per sample)."""
        _, obs, x_ref, theta_ref = self._check_inputs(t_s, obs, x_ref, theta_ref)
        x, x_dot, theta = obs[:, 0], obs[:, 1], obs[:, 2]
        lean = clip(self.lean_k_x * (x - x_ref) + self.lean_k_v * x_dot,
                       -self.lean_max, self.lean_max)
        th_ref = np.where(self.has_lean, theta_ref - lean, theta_ref)
        u_theta = self.tilt.step(obs[:, 2:4].T, th_ref)
        u_x = self.wheel.step(obs[:, 0:2].T, x_ref)
        self.fallen |= (np.abs(theta) > self.fall_cutoff) | np.isnan(theta)
        u = clip(self.alpha * u_theta + self.beta * u_x, -self.torque_limit,
                    self.torque_limit)
        u[self.fallen] = 0.0
        return u

    def telemetry(self) -> dict[str, Array]:
        """``FuzzyController.telemetry`` keys -> (B,) values (copies)."""
        out = self.tilt.telemetry()
        out.update(self.wheel.telemetry())
        return {k: np.array(v) for k, v in out.items()}
