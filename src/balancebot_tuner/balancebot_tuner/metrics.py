"""Episode metrics (docs/metrics.md defines each one precisely) and their aggregation over seeds.

All metrics use the TRUE state of the :class:`~balancebot_tuner.episode.Trajectory` (not the
estimate), the tilt error ``e = theta - theta_ref`` in degrees, and the sample times ``t_s``.
Undefined values (e.g. no settling before the first impulse, no impulse in the scenario) are
``None`` so that the dicts are JSON-ready. Lower is better for every numeric metric, so the
"worst" of an aggregate is the maximum.

Driving (a trajectory with a drive profile, ``traj.drives``): two more metrics,
:data:`DRIVE_METRIC_NAMES` (absent for a planar trajectory), compare the TRUE forward speed
``x_dot`` and yaw rate with the RAW commanded profile, leaving out the samples within
:data:`DRIVE_SETTLE_S` after each command (the shaper's ramp and the loop's transient); and
``x_rms_m`` / ``final_drift_m`` measure the tracking error ``x - x_ref(t)`` against the moving
(shaped) position reference instead of the fixed ``x_ref_m``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

DEFAULT_BAND_DEG = 2.0
DEFAULT_HOLD_S = 0.5
SATURATION_TOLERANCE = 1e-6  # relative: |u| >= limit (1 - tol) counts as saturated

METRIC_NAMES = (
    'tilt_rmse_deg', 'max_abs_tilt_deg', 'settling_time_s', 'settling_time_strict_s',
    'overshoot_deg', 'peak_after_impulse_deg', 'recovery_time_s', 'recovery_time_strict_s',
    'effort_integral_nms', 'u_rms_nm', 'u_max_nm',
    'saturation_fraction', 'final_drift_m', 'x_rms_m', 'fall_time_s',
)
#: Metrics of a driven trajectory only (module doc).
DRIVE_METRIC_NAMES = ('velocity_rmse_mps', 'yaw_rate_rmse_dps')
#: Samples within this time after each drive command are not scored, s.
DRIVE_SETTLE_S = 1.0


class MetricsError(ValueError):
    """A trajectory or a metric option is invalid; the message names it."""


def _first_impulse(disturbances: Sequence[Any]) -> float | None:
    """Start time of the earliest 'pulse' disturbance with a load, or None."""
    times = [float(d.t_s) for d in disturbances if getattr(d, 'kind', 'pulse') == 'pulse'
             and (d.torque_nm != 0.0 or d.force_n != 0.0)]
    return min(times) if times else None


def _settle_index(outside: NDArray[np.bool_]) -> int | None:
    """Index from which ``outside`` stays False to the end; None if the last value is True."""
    if outside.size == 0 or outside[-1]:
        return None
    idx = np.flatnonzero(outside)
    return 0 if idx.size == 0 else int(idx[-1]) + 1


def _dwell_index(outside: NDArray[np.bool_], hold: int) -> int | None:
    """First index from which ``outside`` stays False for ``hold`` samples (or to the end)."""
    n = outside.size
    if n == 0:
        return None
    cs = np.concatenate(([0], np.cumsum(outside, dtype=np.int64)))
    k = np.arange(n)
    stop = np.minimum(k + hold, n)
    ok = (cs[stop] - cs[k]) == 0
    idx = np.flatnonzero(ok)
    return None if idx.size == 0 else int(idx[0])


def drive_mask(t_s: NDArray[np.float64], change_times: Sequence[float],
               settle_s: float = DRIVE_SETTLE_S) -> NDArray[np.bool_]:
    """Samples scored by the drive metrics: not within ``[t_c, t_c + settle_s)`` of a command."""
    t = np.asarray(t_s, dtype=float)
    keep = np.ones(t.shape, dtype=bool)
    for tc in change_times:
        keep &= ~((t >= float(tc) - 1e-9) & (t < float(tc) + settle_s - 1e-9))
    return keep


def drive_metrics(traj: Any, settle_s: float = DRIVE_SETTLE_S) -> dict[str, float | None]:
    """``velocity_rmse_mps`` and ``yaw_rate_rmse_dps`` of a driven trajectory (module doc).

    RMS over the scored samples (:func:`drive_mask`) of ``x_dot - v_cmd`` (m/s) and of the true
    yaw rate minus the commanded one (deg/s); None when no sample is scored (e.g. an early fall).
    """
    t = np.asarray(traj.t_s, dtype=float)
    cmd = np.asarray(traj.drive_cmd, dtype=float)
    sc = getattr(traj, 'design_scenario', None) or traj.scenario
    keep = drive_mask(t, sc.drive_change_times, settle_s)
    if not np.any(keep):
        return dict.fromkeys(DRIVE_METRIC_NAMES)
    v_err = np.asarray(traj.state, dtype=float)[keep, 1] - cmd[keep, 0]
    w_err = np.degrees(np.asarray(traj.yaw_rate_radps, dtype=float)[keep] - cmd[keep, 1])
    return {'velocity_rmse_mps': float(np.sqrt(np.mean(v_err**2))),
            'yaw_rate_rmse_dps': float(np.sqrt(np.mean(w_err**2)))}


def episode_metrics(traj: Any, band_deg: float = DEFAULT_BAND_DEG,
                    hold_s: float = DEFAULT_HOLD_S) -> dict[str, Any]:
    """All metrics of one trajectory (docs/metrics.md).

    ``band_deg``: the small-angle band of settling and recovery; ``hold_s``: how long the tilt
    must stay inside it for the (non-strict) settling and recovery times.
    """
    if not (math.isfinite(band_deg) and band_deg > 0.0):
        msg = f'metrics band_deg must be finite and > 0, got {band_deg!r}'
        raise MetricsError(msg)
    if not (math.isfinite(hold_s) and hold_s >= 0.0):
        msg = f'metrics hold_s must be finite and >= 0, got {hold_s!r}'
        raise MetricsError(msg)
    sc = traj.scenario
    t = np.asarray(traj.t_s, dtype=float)
    state = np.asarray(traj.state, dtype=float)
    if t.ndim != 1 or t.size == 0 or state.shape != (t.size, 4):
        msg = (f'trajectory needs t_s (N,) and state (N, 4) with N > 0, got {t.shape}, '
               f'{state.shape}')
        raise MetricsError(msg)
    fallen = bool(traj.fallen)
    n_cmd = t.size - 1 if fallen else t.size  # the fall row carries no command
    ts = float(sc.sample_time_s)
    hold = max(1, round(hold_s / ts))
    e = np.degrees(state[:, 2]) - float(sc.theta_ref_deg)
    abs_e = np.abs(e)
    outside = abs_e >= band_deg
    t_end = float(sc.duration_s)

    # Events = 'pulse' disturbances (impulses, pushes). A 'fan' is a persistent condition of
    # the environment (it may start at t = 0), so it does not end the settling window.
    starts = sorted(float(d.t_s) for d in sc.disturbances
                    if getattr(d, 'kind', 'pulse') == 'pulse')
    t_first = starts[0] if starts else math.inf
    # Settling and overshoot: from the release to the first event (or the end).
    win = t < t_first - 1e-9
    settling = settling_strict = None
    overshoot = None
    if np.any(win) and not (fallen and traj.fall_time_s is not None
                            and traj.fall_time_s < min(t_first, t_end)):
        ew = e[win]
        k = _settle_index(outside[win])
        settling_strict = None if k is None else float(t[win][k])
        k = _dwell_index(outside[win], hold)
        settling = None if k is None else float(t[win][k])
        nz = np.flatnonzero(ew != 0.0)
        overshoot = 0.0
        if nz.size:
            sign0 = math.copysign(1.0, ew[nz[0]])
            crossed = np.flatnonzero(ew * sign0 <= 0.0)
            crossed = crossed[crossed > nz[0]]
            if crossed.size:
                overshoot = float(np.max(np.abs(ew[crossed[0]:])))

    # Impulse response: from the first impulse to the next event (or the end).
    peak = None
    recovery = recovery_strict = None
    t_imp = _first_impulse(sc.disturbances)
    if t_imp is not None and t_imp < t_end:
        later = [s for s in starts if s > t_imp + 1e-9]
        t_next = later[0] if later else math.inf
        w = (t >= t_imp - 1e-9) & (t < t_next - 1e-9)
        if np.any(w):
            peak = float(np.max(abs_e[w]))
            if not fallen:
                k = _settle_index(outside[w])
                recovery_strict = None if k is None else max(0.0, float(t[w][k]) - t_imp)
                # The dwell search starts when the tilt first leaves the band after the impulse.
                left = np.flatnonzero(outside[w])
                if left.size == 0:
                    recovery = 0.0
                else:
                    k = _dwell_index(outside[w][left[0]:], hold)
                    recovery = None if k is None else float(t[w][left[0] + k]) - t_imp

    u_app = np.asarray(traj.torque_applied_nm, dtype=float)[:n_cmd]
    u_cmd = np.asarray(traj.torque_cmd_nm, dtype=float)[:n_cmd]
    limit = float(sc.actuator.torque_limit_nm)
    if n_cmd > 0:
        effort = float(np.sum(np.abs(u_app)) * ts)
        u_rms = float(np.sqrt(np.mean(u_app**2)))
        u_max = float(np.max(np.abs(u_app)))
        sat = float(np.mean(np.abs(u_cmd) >= limit * (1.0 - SATURATION_TOLERANCE)))
    else:
        effort = u_rms = u_max = sat = 0.0
    final = np.asarray(getattr(traj, 'final_state', state[-1]), dtype=float)
    drives = bool(getattr(traj, 'drives', False))
    if drives:   # the moving reference (module doc); the final one is the last row's
        x_ref = np.asarray(traj.drive_ref, dtype=float)[:, 0]
        x_err = state[:, 0] - x_ref
        final_drift = float(abs(final[0] - x_ref[-1]))
    else:
        x_err = state[:, 0] - float(sc.x_ref_m)
        final_drift = float(abs(final[0] - float(sc.x_ref_m)))
    out = {
        'tilt_rmse_deg': float(np.sqrt(np.mean(e**2))),
        'max_abs_tilt_deg': float(np.max(abs_e)),
        'settling_time_s': settling,
        'settling_time_strict_s': settling_strict,
        'overshoot_deg': overshoot,
        'peak_after_impulse_deg': peak,
        'recovery_time_s': recovery,
        'recovery_time_strict_s': recovery_strict,
        'effort_integral_nms': effort,
        'u_rms_nm': u_rms,
        'u_max_nm': u_max,
        'saturation_fraction': sat,
        'final_drift_m': final_drift,
        'x_rms_m': float(np.sqrt(np.mean(x_err**2))),
        'fell': fallen,
        'fall_time_s': None if not fallen else traj.fall_time_s,
    }
    if drives:
        out.update(drive_metrics(traj))
    return out


def aggregate(metrics: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Combine per-episode metric dicts over seeds (docs/metrics.md, "Aggregation").

    ``fell`` becomes a count; each numeric metric becomes ``{mean, std, worst, n}`` over the
    episodes where it is defined (std with ddof = 1, 0 for a single value; worst = max; all
    None when n = 0).
    """
    items = list(metrics)
    if not items:
        msg = 'aggregate needs at least one metric dict'
        raise MetricsError(msg)
    out: dict[str, Any] = {'episodes': len(items),
                           'fell': int(sum(bool(m.get('fell', False)) for m in items))}
    names = (*METRIC_NAMES, *DRIVE_METRIC_NAMES)
    keys: list[str] = [k for k in names if any(k in m for m in items)]
    keys += sorted({k for m in items for k in m} - set(keys) - {'fell'})
    for key in keys:
        vals = [m.get(key) for m in items]
        nums = [float(v) for v in vals
                if v is not None and not isinstance(v, bool) and math.isfinite(float(v))]
        if not nums:
            out[key] = {'mean': None, 'std': None, 'worst': None, 'n': 0}
            continue
        arr = np.asarray(nums)
        out[key] = {'mean': float(arr.mean()),
                    'std': float(arr.std(ddof=1)) if arr.size > 1 else 0.0,
                    'worst': float(arr.max()), 'n': int(arr.size)}
    return out
