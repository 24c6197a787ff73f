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
    'speed': 'forward speed x_dot (m/s); dashed: commanded',
    'yaw_rate': 'yaw rate (deg/s, + = left); dashed: commanded',
}
#: Quantities of a driven trajectory: the commanded profile is drawn with them (column of
#: ``drive_cmd``, scale to the plotted unit).
DRIVE_QUANTITIES = {'speed': (0, 1.0), 'yaw_rate': (1, 180.0 / math.pi)}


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
    if quantity in DRIVE_QUANTITIES:
        if not getattr(traj, 'drives', False):
            msg = f'plot quantity {quantity!r} needs a driven trajectory (a drive scenario)'
            raise PlotError(msg)
        if quantity == 'speed':
            return t, traj.state[:, 1]
        return t, np.degrees(traj.yaw_rate_radps)
    msg = f'unknown plot quantity {quantity!r}; choose one of {", ".join(QUANTITIES)}'
    raise PlotError(msg)


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _axes(trajs: Mapping[str, Any], what: str, size: tuple[float, float]) -> tuple[Any, Any, Any]:
    """pyplot, figure and axes for a figure of ``trajs`` (PlotError when there are none)."""
    if not trajs:
        msg = f'{what} needs at least one trajectory'
        raise PlotError(msg)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=size)
    return plt, fig, ax


def plot_overlay(trajs: Mapping[str, Any], quantity: str, path: Path | str,
                 title: str = '') -> Path:
    """All controllers' ``quantity`` over time in one axes; returns the PNG path."""
    plt, fig, ax = _axes(trajs, 'plot_overlay', (8, 4))
    for rank, (name, traj) in enumerate(trajs.items()):
        t, y = _series(traj, quantity)
        label = name + (f' (fell {traj.fall_time_s:.2f} s)' if traj.fallen else '')
        ax.plot(t, y, lw=1.0, label=label, zorder=len(trajs) - rank)  # first listed on top
    first = next(iter(trajs.values()))
    for d in first.scenario.disturbances:
        ax.axvspan(d.t_s, d.t_s + d.duration_s, color='0.8', lw=0)
    if quantity in DRIVE_QUANTITIES:
        col, scale = DRIVE_QUANTITIES[quantity]
        ax.plot(first.t_s, first.drive_cmd[:, col] * scale, 'k--', lw=1.0, label='commanded',
                zorder=len(trajs) + 1)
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


def plot_path(trajs: Mapping[str, Any], path: Path | str, title: str = '') -> Path:
    """Top-down path (world x, y of the axle midpoint, equal axes) of driven trajectories."""
    plt, fig, ax = _axes(trajs, 'plot_path', (6, 6))
    for rank, (name, traj) in enumerate(trajs.items()):
        if not getattr(traj, 'drives', False):
            msg = f'plot_path: the trajectory of {name!r} did not drive (no xy path)'
            raise PlotError(msg)
        xy = np.asarray(traj.position_xy_m)
        label = name + (f' (fell {traj.fall_time_s:.2f} s)' if traj.fallen else '')
        ax.plot(xy[:, 0], xy[:, 1], lw=1.0, label=label, zorder=len(trajs) - rank)
        ax.plot(xy[-1, 0], xy[-1, 1], 'o', ms=4, color=f'C{rank}')
    ax.plot(0.0, 0.0, 'k^', ms=7, label='start (heading +x)')
    ax.set_xlabel('x (m, start frame)')
    ax.set_ylabel('y (m, left)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, title, path)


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
    return _save(plt, fig, title, path)


def finite_or_nan(v: Any) -> float:
    """``float(v)`` or NaN for None (table helper)."""
    return math.nan if v is None else float(v)


def _save(plt: Any, fig: Any, title: str, path: Path | str) -> Path:
    """Suptitle, tight layout, PNG at 110 dpi, close; returns the path."""
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _front_2d(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Non-dominated points of (x, y), both minimised, sorted by x."""
    out: list[tuple[float, float]] = []
    for x, y in sorted(points):
        if not out or y < out[-1][1]:
            out.append((x, y))
    return out


def plot_pareto(front: list[Mapping[str, Any]], points: Mapping[str, Mapping[str, Any]],
                path: Path | str, title: str = '') -> Path:
    """Tilt RMSE vs x RMS (marker area: effort) and vs effort; LQR sweep grey, front a line.

    ``front``: one dict per LQR weighting (``tilt_rmse_deg``, ``x_rms_m``,
    ``effort_integral_nms``, ``falls``); ``points``: controller name -> the same keys.
    Weightings with a fall are drawn as crosses and left out of the front.
    """
    if not points:
        msg = 'plot_pareto needs at least one controller point'
        raise PlotError(msg)
    plt = _pyplot()
    keys = ('x_rms_m', 'effort_integral_nms')
    labels = ('x RMS (m)', 'effort: integral of abs(u) dt (N*m*s)')
    ok = [f for f in front if not f['falls'] and f['tilt_rmse_deg'] is not None]
    bad = [f for f in front if f['falls'] and f['tilt_rmse_deg'] is not None]
    efforts = [p['effort_integral_nms'] for p in [*ok, *points.values()]
               if p['effort_integral_nms'] is not None]
    scale = 120.0 / max(max(efforts, default=1.0), 1e-9)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for ax, key, label in zip(axes, keys, labels, strict=True):
        size = (lambda p: scale * p['effort_integral_nms']) if key == 'x_rms_m' else (
            lambda _p: 25.0)
        ax.scatter([f[key] for f in ok], [f['tilt_rmse_deg'] for f in ok],
                   s=[size(f) for f in ok], color='0.65', alpha=0.6, label='LQR weight sweep')
        if bad:
            ax.scatter([f[key] for f in bad], [f['tilt_rmse_deg'] for f in bad], marker='x',
                       color='0.5', label='LQR weighting with falls')
        fr = _front_2d([(f[key], f['tilt_rmse_deg']) for f in ok])
        if fr:
            ax.plot(*zip(*fr, strict=True), '-', color='0.3', lw=1.0, label='LQR front')
        for rank, (name, p) in enumerate(points.items()):
            if p['tilt_rmse_deg'] is None:
                continue
            ax.scatter([p[key]], [p['tilt_rmse_deg']], s=[max(size(p), 20.0)],
                       color=f'C{rank}', edgecolor='k', zorder=3,
                       label=name + (f" ({p['falls']} falls)" if p['falls'] else ''))
            ax.annotate(name, (p[key], p['tilt_rmse_deg']), textcoords='offset points',
                        xytext=(5, 4), fontsize=8)
        if key == 'x_rms_m':
            ax.set_xscale('log')
        ax.set_xlabel(label + (' - marker area: effort' if key == 'x_rms_m' else ''))
        ax.grid(True, which='both', alpha=0.3)
    axes[0].set_ylabel('tilt RMSE (deg)')
    axes[1].legend(fontsize=7, loc='best')
    return _save(plt, fig, title, path)
