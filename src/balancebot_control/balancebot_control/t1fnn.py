"""Type-1 fuzzy neural network (T1FNN) baseline: full-grid rule base, symmetric Gaussians.

Structure (docs/baselines.md): ``n`` normalized inputs, ``N_s`` symmetric Gaussian sets per
input (centres ``c_ij``, spreads ``sigma_ij``), one rule per combination of sets (``N_s^n`` rules,
product t-norm), normalized firing and weighted-average output ``y = sum_r fbar_r w_r``, i.e. the
fuzzy basis function network of Wang & Mendel (1992) / Lin & Lee's FNN with singleton consequents.
All parameters are gradient-adapted with the same laws as the DFLC (``dy/dphi`` below) and the same
learning-rate groups (eta_w, eta_c, eta_sigma), projection and saturation (Table 1 fairness rule).

:class:`GridFuzzyNetwork` also carries ``n_layers`` shifted copies of the grid; with one layer it
is the T1FNN, with several it is the FCMAC of :mod:`balancebot_control.fcmac`.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from balancebot_control.sdfs import Learner, SDFSError, default_centres, default_spread


class T1FNNError(SDFSError):
    """A T1FNN structure or parameter is invalid."""


class GridFuzzyNetwork(Learner):
    """``n_layers`` full grids of symmetric Gaussian sets; one rule per layer and set combination.

    Parameters ``c``, ``sigma`` have shape (L, n, N_s); ``w`` has shape (L * N_s^n,). Layer ``l``
    has its centres shifted by ``l / L`` of the centre spacing (CMAC-style overlapping layers;
    shifted centres outside ``[0, 1]`` are clipped by the projection). All rules of all layers
    are normalized together: ``y = sum_r f_r w_r / sum_r f_r``.

    Gradients, with ``d_lij = z_i - c_lij`` and ``S_lij = sum over rules r of layer l using set j
    of input i of fbar_r (w_r - y)``:
    ``dy/dw_r = fbar_r``, ``dy/dc_lij = S_lij d_lij / sigma_lij^2``,
    ``dy/dsigma_lij = S_lij d_lij^2 / sigma_lij^3``.
    """

    kind = 'grid'

    def __init__(self, n_inputs: int = 2, n_sets: int = 3, n_layers: int = 1, *,
                 w_max: float = 10.0, sigma_min: float = 0.05, sigma_max: float = 1.0,
                 sigma0: float | None = None) -> None:
        super().__init__(n_inputs, n_sets, w_max=w_max, sigma_min=sigma_min, sigma_max=sigma_max)
        if int(n_layers) != n_layers or n_layers < 1:
            msg = f'{self.kind}: n_layers must be an integer >= 1, got {n_layers!r}'
            raise T1FNNError(msg)
        self.n_layers = int(n_layers)
        s0 = default_spread(self.n_sets) if sigma0 is None else float(sigma0)
        if not self.sigma_min <= s0 <= self.sigma_max:
            msg = f'{self.kind}: sigma0={s0!r} outside [sigma_min, sigma_max]'
            raise T1FNNError(msg)
        spacing = 1.0 / (self.n_sets - 1)
        base = default_centres(self.n_sets)
        centres = np.stack([np.tile(np.clip(base + spacing * layer / self.n_layers - (
            0.5 * spacing if self.n_layers > 1 else 0.0), 0.0, 1.0), (self.n_inputs, 1))
            for layer in range(self.n_layers)])
        per_layer = self.n_sets ** self.n_inputs
        self.params = {
            'w': np.zeros(self.n_layers * per_layer),
            'c': centres,
            'sigma': np.full(centres.shape, s0),
        }
        self.groups = {'w': 'w', 'c': 'c', 'sigma': 'sigma'}
        self._pack()
        combos = np.array(list(itertools.product(range(self.n_sets), repeat=self.n_inputs)))
        # one-hot map (L, n, N_s) <- rule r: rule r of layer l uses set combos[r % per_layer]
        self._rule_layer = np.repeat(np.arange(self.n_layers), per_layer)
        self._rule_sets = np.tile(combos, (self.n_layers, 1))          # (R, n)
        self._onehot = np.zeros((self.n_layers * per_layer, self.n_inputs, self.n_sets))
        for r in range(self._onehot.shape[0]):
            for i in range(self.n_inputs):
                self._onehot[r, i, self._rule_sets[r, i]] = 1.0
        self._onehot_layer = np.zeros((self.n_layers * per_layer, self.n_layers))
        self._onehot_layer[np.arange(self._onehot.shape[0]), self._rule_layer] = 1.0
        self._inputs = np.arange(self.n_inputs)
        # flat indices (into the (L, n, N_s) set arrays) of the sets each rule multiplies
        self._n_w = self.n_layers * per_layer
        block = self.n_inputs * self.n_sets
        self._rule_members = [
            tuple(int(self._rule_layer[r]) * block + i * self.n_sets + int(self._rule_sets[r, i])
                  for i in range(self.n_inputs)) for r in range(self._n_w)]

    def _forward(self, zz: NDArray[np.float64]):
        p = self.params
        d = zz[None, :, None] - p['c']                        # (L, n, N_s)
        log_mu = -0.5 * (d / p['sigma']) ** 2
        log_f = log_mu[self._rule_layer[:, None], self._inputs[None, :],
                       self._rule_sets].sum(axis=1)          # (R,)
        f = np.exp(log_f - log_f.max())
        return f / f.sum(), d

    def firing(self, z: ArrayLike) -> NDArray[np.float64]:
        """Normalized firing strengths of all rules (R,)."""
        return self._forward(self._check_z(z))[0]

    def output_and_gradients(self, z: ArrayLike) -> tuple[float, dict[str, NDArray[np.float64]]]:
        """``y`` and the partials listed in the class docstring."""
        fbar, d = self._forward(self._check_z(z))
        w = self.params['w']
        y = float(fbar @ w)
        common = fbar * (w - y)
        # S[l, i, j] = sum_r common_r [layer(r) = l] [set_i(r) = j]
        S = np.einsum('r,rl,rij->lij', common, self._onehot_layer, self._onehot)
        sigma = self.params['sigma']
        g_c = S * d / (sigma * sigma)
        return y, {'w': fbar, 'c': g_c, 'sigma': g_c * d / sigma}


    def _scan(self, z: list[float], p: list[float]):
        """Scalar forward pass: log-memberships, normalized firing, output."""
        n_l, n, n_s = self.n_layers, self.n_inputs, self.n_sets
        n_w = self._n_w
        block = n * n_s
        ds = []
        log_mu = []
        for layer in range(n_l):
            for i in range(n):
                zi = z[i]
                for k in range(n_s):
                    j = layer * block + i * n_s + k
                    d = zi - p[n_w + j]
                    s = p[n_w + n_l * block + j]
                    r = d / s
                    log_mu.append(-0.5 * r * r)
                    ds.append((d, s))
        if n == 2:
            log_f = [log_mu[a] + log_mu[b] for a, b in self._rule_members]
        else:
            log_f = [math.fsum([log_mu[j] for j in rule]) for rule in self._rule_members]
        top = max(log_f)
        f = [math.exp(v - top) for v in log_f]
        total = sum(f)
        fbar = [v / total for v in f]
        y = 0.0
        for r in range(n_w):
            y += fbar[r] * p[r]
        return y, fbar, ds

    def output_floats(self, z: list[float]) -> float:
        """Pure-float output."""
        return self._scan(z, self._flat.tolist())[0]

    def step_floats(self, z: list[float], rate_w: float, rate_c: float,
                    rate_sigma: float) -> float:
        """Pure-float forward pass, gradient step and projection; returns ``y`` before it."""
        p = self._flat.tolist()
        y, fbar, ds = self._scan(z, p)
        n_w = self._n_w
        n_sets_total = len(ds)
        acc = [0.0] * n_sets_total
        for r in range(n_w):
            cr = fbar[r] * (p[r] - y)
            for j in self._rule_members[r]:
                acc[j] += cr
        w_max, s_min, s_max = self.w_max, self.sigma_min, self.sigma_max
        for r in range(n_w):
            w = p[r] + rate_w * fbar[r]
            p[r] = w_max if w > w_max else -w_max if w < -w_max else w
        off_s = n_w + n_sets_total
        for j in range(n_sets_total):
            d, s = ds[j]
            g = acc[j] * d / (s * s)
            c = p[n_w + j] + rate_c * g
            p[n_w + j] = 0.0 if c < 0.0 else 1.0 if c > 1.0 else c
            s_new = s + rate_sigma * g * d / s
            p[off_s + j] = s_min if s_new < s_min else s_max if s_new > s_max else s_new
        self._store(p)
        return y


class T1FNN(GridFuzzyNetwork):
    """The T1FNN baseline: one full grid of ``N_s^n`` rules (9 for two inputs, three sets)."""

    kind = 't1fnn'

    def __init__(self, n_inputs: int = 2, n_sets: int = 3, *, w_max: float = 10.0,
                 sigma_min: float = 0.05, sigma_max: float = 1.0,
                 sigma0: float | None = None) -> None:
        super().__init__(n_inputs, n_sets, 1, w_max=w_max, sigma_min=sigma_min,
                         sigma_max=sigma_max, sigma0=sigma0)
