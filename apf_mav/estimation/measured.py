"""A measurement as the track table uses it: its key, its checks, its measured values.

Split from :mod:`apf_mav.estimation.table`: the track a measurement belongs to
(:func:`track_key`), which derivatives it measures (:func:`measured_pattern`), the receive-time
checks before any filter math (:func:`precheck`), the batches of one measurement
per track (:func:`one_per_track`), and its z and variances for the Kalman
update, stacked over a group (:func:`measured_arrays`) or in plain floats for one
(:func:`measured_floats`). Pure functions; nothing here changes a track.
"""

from __future__ import annotations

import numpy as np

from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.store import TrackKey
from apf_mav.estimation.types import FloatArray, Measurement
from apf_mav.estimation.validate import invalid_reason


def track_key(m: Measurement) -> TrackKey:
    """The table's key of ``m``'s track: (source key, role, id)."""
    return (m.source_key, m.role, m.track_id)


def measured_pattern(m: Measurement) -> tuple[int, ...]:
    """The derivatives ``m`` measures: 0 position, 1 velocity, 2 acceleration."""
    return (0,) + ((1,) if m.vel_ned_m_s is not None else ()) + \
        ((2,) if m.acc_ned_m_s2 is not None else ())


def precheck(m: Measurement, now_s: float, cfg: EstimationConfig) -> tuple[str, str] | None:
    """Why ``m`` is refused before any filter math, as (counter, reason): invalid, or its
    stamp further from the receive time ``now_s`` than the skew budget or the maximum age;
    None when it passes."""
    invalid = invalid_reason(m)
    if invalid is not None:
        return "rejected_invalid", invalid
    skew = m.stamp_s - now_s
    if skew > cfg.skew_budget_s:
        return "rejected_skew", (f"stamp {skew:.3f} s in the future "
                                 f"(skew budget {cfg.skew_budget_s} s)")
    if -skew > cfg.effective_max_age_s:
        return "rejected_skew", (f"stamp {-skew:.3f} s old "
                                 f"(max age {cfg.effective_max_age_s} s)")
    return None


def one_per_track(ms: list[Measurement], pending: list[int]) -> tuple[list[int], list[int]]:
    """``pending`` (indices into ``ms``, in order) split into this round (the first of
    each track) and the later rounds (the rest, in order)."""
    this_round: list[int] = []
    later: list[int] = []
    seen: set[TrackKey] = set()
    for i in pending:
        key = track_key(ms[i])
        if key in seen:
            later.append(i)
        else:
            seen.add(key)
            this_round.append(i)
    return this_round, later


def measured_arrays(ms: list[Measurement], pat: tuple[int, ...], idx: list[int],
                    cfg: EstimationConfig) -> tuple[FloatArray, FloatArray]:
    """z (m, ndim, k) and the variances r (m, k) of the group ``ms[idx]`` with one
    pattern ``pat``."""
    n = cfg.ndim
    cols = [np.stack([ms[i].pos_ned_m[:n] for i in idx])]
    var = [[(ms[i].pos_std_m or cfg.default_pos_std_m) ** 2 for i in idx]]
    if 1 in pat:
        cols.append(np.stack([ms[i].vel_ned_m_s[:n] for i in idx]))  # type: ignore[index]
        var.append([(ms[i].vel_std_m_s or cfg.default_vel_std_m_s) ** 2 for i in idx])
    if 2 in pat:
        cols.append(np.stack([ms[i].acc_ned_m_s2[:n] for i in idx]))  # type: ignore[index]
        var.append([cfg.default_acc_std_m_s2 ** 2] * len(idx))
    return np.stack(cols, axis=2), np.array(var).T


def measured_floats(m: Measurement, pat: tuple[int, ...],
                    cfg: EstimationConfig) -> tuple[list[list[float]], list[float]]:
    """z per axis (one value per measured derivative) and the variances, as floats."""
    n = cfg.ndim
    cols = [m.pos_ned_m[:n].tolist()]
    r = [(m.pos_std_m or cfg.default_pos_std_m) ** 2]
    if 1 in pat and m.vel_ned_m_s is not None:
        cols.append(m.vel_ned_m_s[:n].tolist())
        r.append((m.vel_std_m_s or cfg.default_vel_std_m_s) ** 2)
    if 2 in pat and m.acc_ned_m_s2 is not None:
        cols.append(m.acc_ned_m_s2[:n].tolist())
        r.append(cfg.default_acc_std_m_s2 ** 2)
    return [list(axis) for axis in zip(*cols, strict=True)], r
