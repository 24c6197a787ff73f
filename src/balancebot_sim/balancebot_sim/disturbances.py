"""External loads on the body: impulse torque, push, continuous fan force with slow gusts.

Each :class:`~balancebot_sim.scenario.Disturbance` acts on ``[t_s, t_s + duration_s)``:

* ``kind: pulse`` — constant torque ``torque_nm`` (about +y) and/or force ``force_n`` (along +x at
  the body CoM); the paper's impulse is ``{t_s: 2.0, duration_s: 0.02, torque_nm: 3.0}``, a
  hand push is a short force pulse.
* ``kind: fan`` — constant force ``force_n`` plus an optional gust: a first-order Gauss-Markov
  (discrete Ornstein-Uhlenbeck) force of stationary std ``gust_std_n`` and time constant
  ``gust_time_constant_s``, updated once per control period from the injected generator.

:meth:`Disturbances.period_load` returns the load AVERAGED over one control period (exact overlap
of the active interval with the period), so the simulator holds it over the period (ZOH) and the
impulse ``integral tau dt`` is preserved even when a pulse does not line up with the samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from balancebot_sim.scenario import Disturbance


class DisturbanceError(ValueError):
    """Invalid disturbance evaluation request (e.g. non-positive period)."""


class Disturbances:
    """Evaluate the total body torque (N*m) and force (N) of a set of disturbances.

    Random numbers: :attr:`n_reset_normals` standard normals at :meth:`reset` and
    :attr:`n_step_normals` per :meth:`advance` (one per fan with a gust, in list order), drawn by
    the caller so the simulator keeps one fixed draw order.
    """

    def __init__(self, items: Sequence[Disturbance], sample_time_s: float) -> None:
        if not sample_time_s > 0.0:
            msg = f'sample_time_s must be > 0, got {sample_time_s!r}'
            raise DisturbanceError(msg)
        self.items = tuple(items)
        self.sample_time_s = float(sample_time_s)
        self._gusty = [i for i, d in enumerate(self.items)
                       if d.kind == 'fan' and d.gust_std_n > 0.0]
        self._phi = [math.exp(-self.sample_time_s / self.items[i].gust_time_constant_s)
                     for i in self._gusty]
        self.gust_n = [0.0] * len(self._gusty)

    @property
    def n_reset_normals(self) -> int:
        """Normals consumed by :meth:`reset` (initial gust states, stationary distribution)."""
        return len(self._gusty)

    n_step_normals = n_reset_normals

    def reset(self, normals: Sequence[float] = ()) -> None:
        """Draw the initial gust forces from their stationary law N(0, gust_std_n^2)."""
        self._check(normals)
        self.gust_n = [self.items[i].gust_std_n * float(z)
                       for i, z in zip(self._gusty, normals, strict=True)]

    def advance(self, normals: Sequence[float] = ()) -> None:
        """Move each gust one period on: ``g <- phi g + sqrt(1 - phi^2) sigma z``."""
        self._check(normals)
        for j, (i, z) in enumerate(zip(self._gusty, normals, strict=True)):
            phi = self._phi[j]
            self.gust_n[j] = (phi * self.gust_n[j]
                              + math.sqrt(1.0 - phi * phi) * self.items[i].gust_std_n * float(z))

    def _check(self, normals: Sequence[float]) -> None:
        if len(normals) != len(self._gusty):
            msg = f'expected {len(self._gusty)} gust normals, got {len(normals)}'
            raise DisturbanceError(msg)

    def _gust(self, index: int) -> float:
        return self.gust_n[self._gusty.index(index)] if index in self._gusty else 0.0

    def load_at(self, t_s: float) -> tuple[float, float]:
        """Instantaneous ``(torque_nm, force_n)`` on the body at time ``t_s`` (current gusts)."""
        torque = force = 0.0
        for i, d in enumerate(self.items):
            if d.t_s <= t_s < d.t_s + d.duration_s:
                torque += d.torque_nm
                force += d.force_n + self._gust(i)
        return torque, force

    def period_load(self, t0_s: float, dt_s: float | None = None) -> tuple[float, float]:
        """``(torque_nm, force_n)`` averaged over ``[t0_s, t0_s + dt_s)`` (gusts held)."""
        dt = self.sample_time_s if dt_s is None else float(dt_s)
        if not dt > 0.0:
            msg = f'period_load needs dt_s > 0, got {dt_s!r}'
            raise DisturbanceError(msg)
        t1 = t0_s + dt
        torque = force = 0.0
        for i, d in enumerate(self.items):
            overlap = min(t1, d.t_s + d.duration_s) - max(t0_s, d.t_s)
            if overlap <= 0.0:
                continue
            frac = min(overlap / dt, 1.0)
            torque += frac * d.torque_nm
            force += frac * (d.force_n + self._gust(i))
        return torque, force

    def impulse(self, t0_s: float, t1_s: float) -> tuple[float, float]:
        """Deterministic part of ``(integral torque dt, integral force dt)`` over [t0, t1]."""
        torque = force = 0.0
        for d in self.items:
            overlap = min(t1_s, d.t_s + d.duration_s) - max(t0_s, d.t_s)
            if overlap > 0.0:
                torque += overlap * d.torque_nm
                force += overlap * d.force_n
        return torque, force


def gust_normals(disturbances: Disturbances, rng: np.random.Generator) -> list[float]:
    """Convenience: draw the normals one :meth:`Disturbances.advance` needs."""
    return list(rng.standard_normal(disturbances.n_step_normals))
