"""Input normalization and clipping of a fuzzy branch (paper Section 3.2, eq 5).

Each raw input ``i`` (SI units) is mapped onto ``[0, 1]`` with its range ``[i_min, i_max]`` and
clipped: ``z = clip((i - i_min) / (i_max - i_min), 0, 1)``. The paper's ranges (Section 4):
theta +-20 deg, theta_dot +-150 deg/s, x +-0.20 m, x_dot +-0.60 m/s; here in rad, rad/s, m, m/s
(:data:`PAPER_TILT_RANGES`, :data:`PAPER_WHEEL_RANGES`; ``dflc-literal`` uses them).

The working variants (``dflc``, ``mjaya-dflc``, ``t1fnn``, ``fcmac``) use :data:`TILT_RANGES`
with theta_dot +-400 deg/s (docs/paper-deviations.md): a robot falling back from 30 deg passes
150 deg/s, and a clipped rate input removes the damping of the prior exactly then (measured:
overshoot to -32 deg and a fall from 30 deg; +-400 deg/s recovers from 40 deg).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

PAPER_TILT_RANGES: tuple[tuple[float, float], ...] = (
    (-math.radians(20.0), math.radians(20.0)),      # theta, rad
    (-math.radians(150.0), math.radians(150.0)),    # theta_dot, rad/s
)
PAPER_WHEEL_RANGES: tuple[tuple[float, float], ...] = (
    (-0.20, 0.20),                                  # x, m
    (-0.60, 0.60),                                  # x_dot, m/s
)
#: Working tilt ranges: theta +-20 deg (the paper), theta_dot +-400 deg/s (gyro range 500 deg/s).
TILT_RANGES: tuple[tuple[float, float], ...] = (
    (-math.radians(20.0), math.radians(20.0)),      # theta, rad
    (-math.radians(400.0), math.radians(400.0)),    # theta_dot, rad/s
)
#: Working wheel ranges: the paper's.
WHEEL_RANGES: tuple[tuple[float, float], ...] = PAPER_WHEEL_RANGES


class NormalizationError(ValueError):
    """An input range or an input vector is invalid."""


class Normalizer:
    """Affine map of ``n`` raw inputs onto ``[0, 1]^n`` with clipping (eq 5).

    Parameters
    ----------
    ranges : ``n`` pairs ``(i_min, i_max)`` in the inputs' SI units, ``i_min < i_max``.

    """

    def __init__(self, ranges: Sequence[Sequence[float]]) -> None:
        pairs = [tuple(float(v) for v in r) for r in ranges]
        if not pairs:
            msg = 'normalization ranges must hold at least one (min, max) pair, got none'
            raise NormalizationError(msg)
        for i, pair in enumerate(pairs):
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair) or not pair[0] < pair[1]:
                msg = (f'normalization range {i} must be finite (min, max) with min < max, '
                       f'got {pair!r}')
                raise NormalizationError(msg)
        self.ranges: tuple[tuple[float, float], ...] = tuple(pairs)  # type: ignore[assignment]
        self.n_inputs = len(pairs)
        #: ``z = (i - offset) * scale`` before clipping: ``offset = i_min``,
        #: ``scale = 1 / (i_max - i_min)`` (per input; the hot paths inline this map)
        self.offset: tuple[float, ...] = tuple(p[0] for p in pairs)
        self.scale: tuple[float, ...] = tuple(1.0 / (p[1] - p[0]) for p in pairs)

    def normalize(self, inputs: ArrayLike) -> NDArray[np.float64]:
        """Return ``z`` in ``[0, 1]^n`` for raw ``inputs`` (n,) (eq 5); NaN is rejected."""
        values = np.asarray(inputs, dtype=float).ravel()
        if values.shape != (self.n_inputs,):
            msg = f'normalizer expects {self.n_inputs} inputs, got shape {np.shape(inputs)}'
            raise NormalizationError(msg)
        return np.array(self.normalize_floats(values.tolist()))

    def normalize_floats(self, inputs: Sequence[float]) -> list[float]:
        """Pure-float :meth:`normalize` (no shape check beyond the length), for the hot path."""
        if len(inputs) != self.n_inputs:
            msg = f'normalizer expects {self.n_inputs} inputs, got {len(inputs)}: {inputs!r}'
            raise NormalizationError(msg)
        out = []
        for v, lo, inv in zip(inputs, self.offset, self.scale, strict=True):
            if math.isnan(v):
                msg = f'normalizer input is NaN: {list(inputs)!r}'
                raise NormalizationError(msg)
            z = (v - lo) * inv
            out.append(0.0 if z < 0.0 else 1.0 if z > 1.0 else z)
        return out

    def denormalize(self, z: ArrayLike) -> NDArray[np.float64]:
        """Inverse map of :meth:`normalize` (no clipping), for plots and prior fitting."""
        zz = np.asarray(z, dtype=float)
        lo = np.array(self.offset)
        return lo + zz / np.array(self.scale)
