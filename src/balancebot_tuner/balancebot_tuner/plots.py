"""Comparison figures (paper Figs 6-9 and 11-14) and DFLC learning-parameter trajectories.

matplotlib with the Agg backend (no display); one PNG per figure. Inputs are
:class:`~balancebot_tuner.episode.Trajectory` objects, one per controller, same scenario and seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: figure key -> (y label, function of a trajectory -> (t, y))
QUANTITIES = {
    'tilt': 'tilt angle theta (deg)',
    'control': 'control signal u (N*m, applied)',
    'tilt_error': 'tilt tracking error e = theta_ref - theta (deg)',
    'wheel_displacement': 'wheel displacement x (m)',
}


class PlotError(ValueError):
    """A plot request is invalid."""


def _series(traj: Any, quantity: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(traj.t_s)
    if quantity == 'tilt':
        return t, np.degrees(traj.state[:, 2])
    if quantity == 'control':
        return t, np.asarray(traj.torque_applied_nm)
    if quantity == 'tilt_error':
        return t, traj.scenario.theta_ref_deg - np.degrees(traj.state[:, 2])
    if quantity == 'wheel_displacement':
        return t, traj.state[:, 0]
    msg = f'unknown plot quantity {quantity!r}; choose one of {", ".join(QUANTITIES)}'
    raise PlotError(msg)


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def plot_overlay(trajs: Mapping[str, Any], quantity: str, path: Path | str,
                 title: str = '') -> Path:
    """All controllers' ``quantity`` over time in one axes; returns the PNG path."""
    if not trajs:
        msg = 'plot_overlay needs at least one trajectory'
        raise PlotError(msg)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for rank, (name, traj) in enumerate(trajs.items()):
        t, y = _series(traj, quantity)
        label = name + (f' (fell {traj.fall_time_s:.2f} s)' if traj.fallen else '')
        ax.plot(t, y, lw=1.0, label=label, zorder=len(trajs) - rank)  # first listed on top
    for d in next(iter(trajs.values())).scenario.disturbances:
        ax.axvspan(d.t_s, d.t_s + d.duration_s, color='0.8', lw=0)
    ax.set_xlabel('time (s)')
    ax.set_ylabel(QUANTITIES[quantity])
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_learning(traj: Any, path: Path | str, title: str = '') -> Path:
    """Learning-parameter trajectories from ``traj.telemetry`` (w, c, spreads of both branches)."""
    tel = traj.telemetry
    if not tel:
        msg = f'trajectory of {traj.controller_name!r} has no telemetry to plot'
        raise PlotError(msg)
    groups = [(b, g) for b in ('tilt', 'wheel') for g in ('w', 'c', 'sigma')]
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    t = np.asarray(traj.t_s)
    for ax, (branch, group) in zip(axes.ravel(), groups, strict=True):
        prefix = f'{branch}.{group}'
        keys = sorted(k for k in tel if k.startswith(prefix) and not k.endswith(('.e', '.u')))
        for key in keys:
            ax.plot(t, tel[key], lw=0.9, label=key.split('.', 1)[1])
        ax.set_title(f'{branch}: {"consequents w" if group == "w" else group}', fontsize=9)
        ax.grid(True, alpha=0.3)
        if keys and len(keys) <= 6:
            ax.legend(fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel('time (s)')
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def finite_or_nan(v: Any) -> float:
    """``float(v)`` or NaN for None (table helper)."""
    return math.nan if v is None else float(v)
