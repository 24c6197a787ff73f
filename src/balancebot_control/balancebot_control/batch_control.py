"""Batched controllers: B episodes' controllers stepped together as ``(B, ...)`` arrays.

Row ``b`` of a :class:`BatchController` is the scalar controller ``controllers[b]`` given to
:func:`make_batch_controller`: its parameters (learning rates, priors, gains, limits, which all
depend on the row's scenario and options) and its current state (adapted parameters, fall latch,
integrators) are copied into the batch, so one batch can mix scenarios, seeds and learning rates.
``compute`` returns, row by row, what the scalar ``compute`` would have returned for the same
observation (same operations in the same order: equal to floating-point rounding, tested to
1e-9 in test_batch_control*.py). The scalar objects are not modified by the batch.

Episodes that end (fall, end of horizon) are dropped with :meth:`BatchController.keep`.
No ROS; the ROS nodes keep the scalar pure-float path.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from balancebot_control.interfaces import Controller, ControllerError


class BatchControlError(ControllerError):
    """Invalid batch input (shapes, row indices, mixed controller types)."""


class BatchController(Protocol):
    """``B`` controllers stepped together; row ``b`` = the scalar controller it was copied from."""

    name: str

    @property
    def size(self) -> int:
        """Number of rows ``B`` currently held."""
        ...

    def compute(self, t_s: NDArray[np.float64], obs: NDArray[np.float64],
                x_ref: NDArray[np.float64], theta_ref: NDArray[np.float64],
                ) -> NDArray[np.float64]:
        """Torque commands (B,), N*m; adapts the rows' parameters like the scalar ``compute``.

        ``t_s`` (B,) sample times, s; ``obs`` (B, 4) ``[x m, x_dot m/s, theta rad,
        theta_dot rad/s]``; references ``x_ref`` (B,) m and ``theta_ref`` (B,) rad.
        """
        ...

    def keep(self, index: NDArray[np.intp]) -> None:
        """Keep only rows ``index`` (in that order); the others (ended episodes) are dropped."""
        ...


def check_rows(index: NDArray[np.intp] | Sequence[int], size: int) -> NDArray[np.intp]:
    """``index`` as an integer array of distinct rows in ``[0, size)`` (else BatchControlError)."""
    idx = np.asarray(index)
    if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
        msg = f'keep() needs a 1-D integer row index, got {index!r}'
        raise BatchControlError(msg)
    idx = idx.astype(np.intp)
    if idx.size and (idx.min() < 0 or idx.max() >= size or np.unique(idx).size != idx.size):
        msg = f'keep() rows must be distinct and in [0, {size}), got {idx.tolist()!r}'
        raise BatchControlError(msg)
    return idx


class RowBatch:
    """Base of the batched cores: per-row arrays (row = last axis) named in ``_row_arrays``.

    :meth:`keep` re-indexes them and the sub-batches of ``_children`` (a copy, in the given
    order); subclasses that hold views rebuild them in :meth:`_take`.
    """

    _row_arrays: tuple[str, ...] = ()
    _children: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of rows ``B`` currently held."""
        return int(np.shape(getattr(self, self._row_arrays[0]))[-1])

    def keep(self, index: NDArray[np.intp] | Sequence[int]) -> None:
        """Keep only rows ``index`` (distinct, in that order); the others are dropped."""
        self._take(check_rows(index, self.size))

    def _take(self, idx: NDArray[np.intp]) -> None:
        for name in self._row_arrays:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[..., idx]))
        for name in self._children:
            getattr(self, name)._take(idx)

    def _check_inputs(self, t_s: ArrayLike, obs: ArrayLike, x_ref: ArrayLike,
                      theta_ref: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """The compute inputs as float arrays of shapes (B,), (B, 4), (B,), (B,); NaN rejected."""
        b = self.size
        o = np.asarray(obs, dtype=float)
        if o.shape != (b, 4):
            msg = f'{type(self).__name__}: obs must have shape ({b}, 4), got {o.shape}'
            raise BatchControlError(msg)
        if np.isnan(o).any():
            bad = np.isnan(o).any(axis=1)
            msg = (f'{type(self).__name__}: NaN observation in row(s) '
                   f'{np.flatnonzero(bad).tolist()}: {o[bad].tolist()}')
            raise BatchControlError(msg)
        out = []
        for label, value in (('t_s', t_s), ('x_ref', x_ref), ('theta_ref', theta_ref)):
            v = np.asarray(value, dtype=float)
            if v.shape != (b,):
                if v.ndim:
                    msg = f'{type(self).__name__}: {label} must have shape ({b},), got {v.shape}'
                    raise BatchControlError(msg)
                v = np.full(b, float(v))
            out.append(v)
        return out[0], o, out[1], out[2]


def clip(x: ArrayLike, lo: ArrayLike, hi: ArrayLike,
         out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """``min(max(x, lo), hi)`` elementwise: the scalar paths' saturation (NaN stays NaN).

    Two ufunc calls, without ``np.clip``'s Python-level wrapper (which costs more than the
    arithmetic at these sizes).
    """
    return np.minimum(np.maximum(x, lo, out=out), hi, out=out)


def make_batch_controller(controllers: Sequence[Controller]) -> BatchController | None:
    """Batch of the scalar ``controllers`` (built and reset), or None without a batched version.

    Supported: :class:`~.lqr.LQRController`, :class:`~.pid.PIDController` and
    :class:`~.learning.FuzzyController` (dflc, dflc-literal, mjaya-dflc, t1fnn, fcmac) - exact
    classes, since a subclass may change ``compute``. All controllers must be of one class (and,
    for the fuzzy ones, one learner structure); rows may differ in every parameter (scenario,
    learning rates, priors, options). None: the caller loops over the scalar objects.
    """
    from balancebot_control.batch_classical import BatchLQR, BatchPID
    from balancebot_control.batch_fuzzy import BatchFuzzyController, fuzzy_batchable
    from balancebot_control.learning import FuzzyController
    from balancebot_control.lqr import LQRController
    from balancebot_control.pid import PIDController

    if not controllers:
        msg = 'make_batch_controller needs at least one controller'
        raise BatchControlError(msg)
    kinds = {type(c) for c in controllers}
    if len(kinds) > 1:
        msg = f'a batch mixes controller classes {sorted(k.__name__ for k in kinds)}'
        raise BatchControlError(msg)
    kind = kinds.pop()
    if kind is LQRController:
        return BatchLQR(controllers)  # type: ignore[arg-type]
    if kind is PIDController:
        return BatchPID(controllers)  # type: ignore[arg-type]
    if kind is FuzzyController and all(fuzzy_batchable(c) for c in controllers):
        return BatchFuzzyController(controllers)  # type: ignore[arg-type]
    return None
