"""Fuzzy CMAC (FCMAC) baseline: overlapping association layers of Gaussian receptive fields.

Structure (docs/baselines.md): like a CMAC, the normalized input space is covered by ``L``
association layers whose blocks are shifted against each other by a fraction ``1/L`` of the
block width; each block of each input is a Gaussian receptive field (centre, spread), a layer's
hypercubes are the products of one block per input, and every hypercube holds one weight. This is
the Gaussian-basis CMAC of Chiang & Lin (1996) / the fuzzy CMAC of Lin & Peng (2004), with the
outputs normalized over all hypercubes so that the command is a convex combination of the weights
(bounded by ``w_max`` like the DFLC and T1FNN). Default: ``L = 2`` layers of ``N_s = 3`` blocks per
input, i.e. 18 hypercubes for two inputs. Adapted with the same gradient laws and learning-rate
groups as the DFLC (Table 1 fairness rule).
"""

from __future__ import annotations

from balancebot_control.t1fnn import GridFuzzyNetwork, T1FNNError


class FCMACError(T1FNNError):
    """An FCMAC structure or parameter is invalid."""


class FCMAC(GridFuzzyNetwork):
    """``n_layers`` shifted layers of ``N_s`` Gaussian receptive fields per input."""

    kind = 'fcmac'

    def __init__(self, n_inputs: int = 2, n_sets: int = 3, n_layers: int = 2, *,
                 w_max: float = 10.0, sigma_min: float = 0.05, sigma_max: float = 1.0,
                 sigma0: float | None = None) -> None:
        if int(n_layers) != n_layers or n_layers < 2:
            msg = f'fcmac: n_layers must be an integer >= 2 (overlapping layers), got {n_layers!r}'
            raise FCMACError(msg)
        super().__init__(n_inputs, n_sets, n_layers, w_max=w_max, sigma_min=sigma_min,
                         sigma_max=sigma_max, sigma0=sigma0)
