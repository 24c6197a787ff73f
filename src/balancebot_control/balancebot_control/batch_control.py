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
from numpy.typing import NDArray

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


def make_batch_controller(controllers: Sequence[Controller]) -> BatchController | None:
    """Batch of the scalar ``controllers`` (built and reset), or None without a batched version.

    All controllers must be of one type (one registry name); with None the caller loops over
    the scalar objects instead.
    """
    if not controllers:
        msg = 'make_batch_controller needs at least one controller'
        raise BatchControlError(msg)
    return None
