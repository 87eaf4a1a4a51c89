"""The track table: one constant-acceleration Kalman filter per (source, role, id).

Single-threaded by design: the daemon's loop drains the Zenoh ring buffer, calls
:meth:`TrackTable.ingest` for each decoded measurement, then :meth:`TrackTable.estimates`
at its tick time. Nothing here blocks, sleeps or does I/O.

Lifecycle of a track::

    first measurement -> tentative --(M of first N accepted)--> confirmed
    tentative that misses M of N -> deleted
    no update for coast_after_s -> coasting (prediction only, covariance grows)
    no update for delete_after_s -> deleted (on the next estimates() call)
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.stats import chi2

from apf_mav.estimation import kalman
from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.types import FloatArray, Measurement, Role, Shape, TrackEstimate

log = logging.getLogger(__name__)

COUNTER_NAMES = ("accepted", "rejected_gate", "dropped_old", "dropped_duplicate",
                 "rejected_skew", "rejected_full", "rejected_invalid", "created", "confirmed",
                 "deleted", "reinitialised")

TrackKey = tuple[str | None, str, str]


@dataclass(slots=True)
class _Track:
    """Mutable filter state of one track (internal to the table)."""

    track_id: str
    role: Role
    source_key: str | None
    x: FloatArray            # (3 ndim,) state at last_stamp_s
    p: FloatArray            # (3 ndim, 3 ndim)
    last_stamp_s: float
    down_m: float            # last measured down position (2-D mode reports it)
    down_var_m2: float
    shape: Shape
    confirmed: bool = False
    hits: int = 1
    trials: int = 1
    gated_in_row: int = 0
    base_radius_m: float = field(default=0.0)


@lru_cache(maxsize=64)
def _gate_threshold(probability: float, dof: int) -> float:
    return float(chi2.ppf(probability, dof))


@lru_cache(maxsize=16)
def _h_matrix(ndim: int, derivatives: tuple[int, ...]) -> FloatArray:
    h = kalman.measurement_matrix(ndim, derivatives)
    h.setflags(write=False)
    return h


class TrackTable:
    """Tracks keyed by (source key, role, id), each a constant-acceleration Kalman filter.

    Parameters
    ----------
    config : EstimationConfig

    Attributes
    ----------
    counters : dict[str, int]
        ``accepted``, ``rejected_gate``, ``dropped_old`` (older than the track's last
        update), ``dropped_duplicate`` (same stamp as the last update), ``rejected_skew``
        (stamp outside [now - max_age_s, now + skew_budget_s]), ``rejected_full`` (table
        at ``max_tracks``), ``rejected_invalid`` (non-finite or wrongly shaped values: the
        codec never lets those through, this guards other callers), ``created``,
        ``confirmed``, ``deleted``, ``reinitialised``. Every ingest increments exactly one
        of ``accepted``, ``rejected_*`` or ``dropped_*``.
    """

    def __init__(self, config: EstimationConfig | None = None) -> None:
        self.config = config or EstimationConfig()
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self._tracks: dict[TrackKey, _Track] = {}

    def __len__(self) -> int:
        return len(self._tracks)

    # ------------------------------------------------------------------ ingest
    def ingest(self, m: Measurement, now_s: float) -> tuple[bool, str | None]:
        """Fold one measurement into its track (creating it if new).

        Parameters
        ----------
        m : Measurement
            Already validated (finite, right shapes); see :mod:`apf_mav.io.codec`.
        now_s : float
            The receive clock, UNIX epoch seconds, for the skew check.

        Returns
        -------
        (accepted, reason) : reason is ``None`` when accepted, else a sentence saying
        why the measurement was not used (and the matching counter was incremented).
        """
        cfg = self.config
        invalid = _invalid(m)
        if invalid is not None:
            return self._reject("rejected_invalid", invalid)
        skew = m.stamp_s - now_s
        if skew > cfg.skew_budget_s:
            return self._reject("rejected_skew", f"stamp {skew:.3f} s in the future "
                                f"(skew budget {cfg.skew_budget_s} s)")
        if -skew > cfg.max_age_s:
            return self._reject("rejected_skew", f"stamp {-skew:.3f} s old "
                                f"(max age {cfg.max_age_s} s)")
        key: TrackKey = (m.source_key, m.role, m.track_id)
        track = self._tracks.get(key)
        if track is None:
            return self._create(key, m)
        if m.stamp_s == track.last_stamp_s:
            return self._reject("dropped_duplicate", f"duplicate of the update at stamp "
                                f"{m.stamp_s:.6f}")
        if m.stamp_s < track.last_stamp_s:
            return self._reject("dropped_old", f"stamp {track.last_stamp_s - m.stamp_s:.3f} s "
                                f"older than the track's last update")
        return self._update(key, track, m)

    def _reject(self, counter: str, reason: str) -> tuple[bool, str]:
        self.counters[counter] += 1
        return False, reason

    def _measurement(self, m: Measurement) -> tuple[FloatArray, FloatArray, FloatArray]:
        """z, R and H for a measurement (position, then velocity / acceleration if given)."""
        cfg, n = self.config, self.config.ndim
        parts = [m.pos_ned_m[:n]]
        variances = [np.full(n, (m.pos_std_m or cfg.default_pos_std_m) ** 2)]
        derivatives = [0]
        if m.vel_ned_m_s is not None:
            parts.append(m.vel_ned_m_s[:n])
            variances.append(np.full(n, (m.vel_std_m_s or cfg.default_vel_std_m_s) ** 2))
            derivatives.append(1)
        if m.acc_ned_m_s2 is not None:
            parts.append(m.acc_ned_m_s2[:n])
            variances.append(np.full(n, cfg.default_acc_std_m_s2**2))
            derivatives.append(2)
        z = np.concatenate(parts)
        return z, np.diag(np.concatenate(variances)), _h_matrix(n, tuple(derivatives))

    def _initial_state(self, m: Measurement) -> tuple[FloatArray, FloatArray]:
        cfg, n = self.config, self.config.ndim
        x = np.zeros(kalman.ORDER * n)
        var = np.empty(kalman.ORDER * n)
        pos_var = (m.pos_std_m or cfg.default_pos_std_m) ** 2
        vel_var = ((m.vel_std_m_s or cfg.default_vel_std_m_s) ** 2 if m.vel_ned_m_s is not None
                   else cfg.init_vel_std_m_s**2)
        acc_var = (cfg.default_acc_std_m_s2**2 if m.acc_ned_m_s2 is not None
                   else cfg.init_acc_std_m_s2**2)
        for axis in range(n):
            i = kalman.ORDER * axis
            x[i] = m.pos_ned_m[axis]
            if m.vel_ned_m_s is not None:
                x[i + 1] = m.vel_ned_m_s[axis]
            if m.acc_ned_m_s2 is not None:
                x[i + 2] = m.acc_ned_m_s2[axis]
            var[i:i + 3] = (pos_var, vel_var, acc_var)
        return x, np.diag(var)

    def _create(self, key: TrackKey, m: Measurement,
                reinitialised: bool = False) -> tuple[bool, str | None]:
        if len(self._tracks) >= self.config.max_tracks:
            return self._reject("rejected_full", f"track table full ({self.config.max_tracks} "
                                "tracks); new track refused")
        x, p = self._initial_state(m)
        track = _Track(track_id=m.track_id, role=m.role, source_key=m.source_key, x=x, p=p,
                       last_stamp_s=m.stamp_s, down_m=float(m.pos_ned_m[2]),
                       down_var_m2=(m.pos_std_m or self.config.default_pos_std_m) ** 2,
                       shape=m.shape, base_radius_m=_base_radius(m.shape))
        self._tracks[key] = track
        if not reinitialised:
            self.counters["created"] += 1
        self.counters["accepted"] += 1
        self._maybe_confirm(key, track)
        log.debug("track %s created", key)
        return True, None

    def _update(self, key: TrackKey, track: _Track, m: Measurement) -> tuple[bool, str | None]:
        cfg = self.config
        x, p = kalman.predict_one(track.x, track.p, m.stamp_s - track.last_stamp_s, cfg.ndim,
                                  cfg.jerk_psd_m2_s5)
        z, r, h = self._measurement(m)
        y, s, d2 = kalman.innovation(x, p, z, r, h)
        threshold = _gate_threshold(cfg.gate_probability, z.shape[0])
        if not track.confirmed:
            track.trials += 1
        if d2 > threshold:
            track.gated_in_row += 1
            if track.gated_in_row >= cfg.max_consecutive_gated:
                del self._tracks[key]
                self.counters["reinitialised"] += 1
                return self._create(key, m, reinitialised=True)
            self._fail_tentative(key, track)
            return self._reject("rejected_gate", f"outside the gate (Mahalanobis d^2 "
                                f"{d2:.1f} > {threshold:.1f})")
        track.x, track.p = kalman.apply_update(x, p, y, s, r, h)
        track.last_stamp_s = m.stamp_s
        track.down_m = float(m.pos_ned_m[2])
        track.down_var_m2 = (m.pos_std_m or cfg.default_pos_std_m) ** 2
        track.gated_in_row = 0
        # The latest shape wins (a polygon's vertices are an array: no != comparison).
        track.shape, track.base_radius_m = m.shape, _base_radius(m.shape)
        if not track.confirmed:
            track.hits += 1
        self.counters["accepted"] += 1
        self._maybe_confirm(key, track)
        return True, None

    def _maybe_confirm(self, key: TrackKey, track: _Track) -> None:
        if not track.confirmed and track.hits >= self.config.confirm_m:
            track.confirmed = True
            self.counters["confirmed"] += 1
            log.debug("track %s confirmed", key)

    def _fail_tentative(self, key: TrackKey, track: _Track) -> None:
        """Delete a tentative track that can no longer reach M hits in its first N."""
        cfg = self.config
        if track.confirmed:
            return
        if track.hits + (cfg.confirm_n - track.trials) < cfg.confirm_m:
            del self._tracks[key]
            self.counters["deleted"] += 1
            log.debug("tentative track %s deleted (missed %d of %d)", key, cfg.confirm_m,
                      cfg.confirm_n)

    # --------------------------------------------------------------- estimates
    def estimates(self, t_s: float) -> list[TrackEstimate]:
        """Every live track predicted to ``t_s`` (UNIX epoch seconds), vectorised.

        Tracks not updated for ``delete_after_s`` are deleted first. The table's
        filter states are not changed by prediction: asking for any time, in any order,
        gives the same answers.
        """
        cfg = self.config
        expired = [k for k, tr in self._tracks.items()
                   if t_s - tr.last_stamp_s > cfg.delete_after_s]
        for k in expired:
            del self._tracks[k]
            self.counters["deleted"] += 1
            log.debug("track %s deleted (no update for %.1f s)", k, cfg.delete_after_s)
        if not self._tracks:
            return []
        tracks = list(self._tracks.values())
        ages = t_s - np.array([tr.last_stamp_s for tr in tracks])
        xs, ps = kalman.predict_batch(np.stack([tr.x for tr in tracks]),
                                      np.stack([tr.p for tr in tracks]), ages, cfg.ndim,
                                      cfg.jerk_psd_m2_s5)
        return self._estimates_from(tracks, xs, ps, ages, t_s)

    def _estimates_from(self, tracks: list[_Track], xs: FloatArray, ps: FloatArray,
                        ages: FloatArray, t_s: float) -> list[TrackEstimate]:
        """Build the estimates of predicted states ``xs`` (m, 3n), ``ps`` (m, 3n, 3n)."""
        cfg, n, m = self.config, self.config.ndim, len(tracks)
        pos, vel, acc = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros((m, 3))
        pos[:, :n], vel[:, :n], acc[:, :n] = xs[:, 0::3], xs[:, 1::3], xs[:, 2::3]
        cov = np.zeros((m, 3, 3))
        cov[:, :n, :n] = ps[:, 0::3, 0::3]
        if n == 2:
            pos[:, 2] = [tr.down_m for tr in tracks]
            cov[:, 2, 2] = [tr.down_var_m2 for tr in tracks]
        sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(cov[:, :n, :n])[:, -1], 0.0))
        radius = (np.array([tr.base_radius_m for tr in tracks]) + cfg.k_sigma * sigma).tolist()
        coast = cfg.coast_after_s
        return [TrackEstimate(
                    track_id=tr.track_id, role=tr.role, stamp_s=t_s, pos_ned_m=p_, vel_ned_m_s=v_,
                    acc_ned_m_s2=a_, pos_cov=c_,
                    status=("coasting" if age > coast else
                            "confirmed" if tr.confirmed else "tentative"),
                    radius_m=r_, polygon=_polygon_of(tr.shape), age_s=age,
                    source_key=tr.source_key)
                for tr, p_, v_, a_, c_, age, r_ in zip(tracks, pos, vel, acc, cov, ages.tolist(),
                                                       radius, strict=True)]


def _polygon_of(shape: Shape) -> FloatArray | None:
    if shape is not None and shape[0] == "polygon" and isinstance(shape[1], np.ndarray):
        return shape[1]
    return None


def _finite_vector(v: FloatArray | None) -> bool:
    return v is None or (isinstance(v, np.ndarray) and v.shape == (3,)
                         and bool(np.isfinite(v).all()))


def _invalid(m: Measurement) -> str | None:
    """Why a measurement cannot enter a filter (non-finite, wrong shape), or None."""
    if not math.isfinite(m.stamp_s):
        return "stamp is not finite"
    if m.pos_ned_m is None or not _finite_vector(m.pos_ned_m):
        return "position must be 3 finite numbers"
    if not (_finite_vector(m.vel_ned_m_s) and _finite_vector(m.acc_ned_m_s2)):
        return "velocity and acceleration must be 3 finite numbers when given"
    for name, std in (("position_std", m.pos_std_m), ("velocity_std", m.vel_std_m_s)):
        if std is not None and not (math.isfinite(std) and std > 0.0):
            return f"{name} must be finite and > 0"
    return None


def _base_radius(shape: Shape) -> float:
    if shape is not None and shape[0] == "sphere":
        return float(shape[1])
    return 0.0
