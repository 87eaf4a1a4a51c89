"""The track table: constant-acceleration Kalman tracks keyed by (source, role, id), as arrays.

Single-threaded by design. Per tick the daemon calls, in this order::

    table.observe_clocks(wall_s, monotonic_s)   # re-bases stamps after a wall-clock step
    table.set_vehicle(pos_ned_m, vel_ned_m_s)   # for eviction when the table is full
    table.ingest_many(measurements, recv_s)     # or ingest(m, now_s) one at a time
    table.prune(wall_s)                         # delete expired tracks (explicit)
    snap = table.snapshot(wall_s)               # every track predicted to now, as arrays

Nothing here blocks, sleeps or does I/O. The filter math is :mod:`apf_mav.estimation.kalman`
(filterpy's equations, per axis, vectorised over tracks); the storage is
:class:`~apf_mav.estimation.store.TrackStore` (stacked arrays, one row per track).

Lifecycle of a track::

    first measurement -> tentative --(M of first N accepted)--> confirmed
    tentative that misses M of N -> deleted
    no update for coast_after_s -> coasting (prediction only, covariance grows)
    no update for delete_after_s -> deleted by prune()

A full table (``max_tracks``) never refuses the obstacle that matters: a new obstacle
evicts the least threatening obstacle kept (:mod:`apf_mav.estimation.evict`) when it is
itself more threatening, and is refused otherwise; goal-role tracks are capped
(``max_goal_tracks``) and never evicted by obstacles. Every eviction and refusal is
counted.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from apf_mav.estimation import kalman
from apf_mav.estimation.chi2 import quantile
from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.evict import choose_victim
from apf_mav.estimation.measured import (
    measured_arrays,
    measured_floats,
    measured_pattern,
    one_per_track,
    precheck,
    track_key,
)
from apf_mav.estimation.snapshots import build_estimates, build_snapshot
from apf_mav.estimation.store import GOAL, TrackKey, TrackStore
from apf_mav.estimation.types import FloatArray, Measurement, TrackEstimate, TrackSnapshot

log = logging.getLogger(__name__)

COUNTER_NAMES = ("accepted", "rejected_gate", "dropped_old", "dropped_duplicate",
                 "rejected_skew", "rejected_full", "rejected_invalid", "created", "confirmed",
                 "deleted", "reinitialised", "evicted", "clock_steps", "origin_rebases")
#: the counters of which exactly one is incremented per ingested measurement
OUTCOME_COUNTERS = ("accepted", "rejected_gate", "dropped_old", "dropped_duplicate",
                    "rejected_skew", "rejected_full", "rejected_invalid")

Result = tuple[bool, str | None]
_SCALAR_MAX = 4  # groups up to this size take the plain-float path


class TrackTable:
    """Tracks keyed by (source key, role, id), each a constant-acceleration Kalman filter.

    Parameters
    ----------
    config : EstimationConfig

    Attributes
    ----------
    counters : dict[str, int]
        ``accepted``, ``rejected_gate``, ``dropped_old`` (older than the track's last
        update), ``dropped_duplicate``, ``rejected_skew``, ``rejected_full`` (a new track
        the full table would not take), ``rejected_invalid`` (non-finite or out of the
        physical bounds), ``created``, ``confirmed``, ``deleted`` (expired or failed
        M-of-N), ``reinitialised``, ``evicted`` (dropped to make room for a more
        threatening one), ``clock_steps``. Every ingest increments exactly one of
        :data:`OUTCOME_COUNTERS`.
    """

    def __init__(self, config: EstimationConfig | None = None) -> None:
        self.config = cfg = config or EstimationConfig()
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self._store = TrackStore(cfg.ndim, cfg.max_tracks)
        self._vehicle_pos: FloatArray | None = None
        self._vehicle_vel = np.zeros(3)
        self._clock_offset_s: float | None = None
        self._goal_quota = min(cfg.max_goal_tracks, cfg.max_tracks)

    def __len__(self) -> int:
        return self._store.n

    # ------------------------------------------------------------- tick inputs
    def set_vehicle(self, pos_ned_m: FloatArray, vel_ned_m_s: FloatArray | None = None) -> None:
        """The vehicle's position (and velocity) for ranking threats when the table is full.

        Non-finite values are ignored (the previous ones are kept).
        """
        pos = np.asarray(pos_ned_m, dtype=float).reshape(-1)
        if pos.shape == (3,) and np.isfinite(pos).all():
            self._vehicle_pos = pos.copy()
        if vel_ned_m_s is not None:
            vel = np.asarray(vel_ned_m_s, dtype=float).reshape(-1)
            if vel.shape == (3,) and np.isfinite(vel).all():
                self._vehicle_vel = vel.copy()

    def observe_clocks(self, wall_s: float, monotonic_s: float) -> float:
        """Detect a wall-clock step and re-base the tracks' stamps by it.

        The tracks' stamps are wall-clock (UNIX) times. If ``wall_s - monotonic_s`` moved
        by more than ``clock_step_threshold_s`` since the last call, the wall clock was
        stepped (NTP, an operator, a VM resume): every stored stamp is shifted by the
        same step, so each track keeps its age instead of all of them looking stale (or
        fresh) at once; the step is logged and counted (``clock_steps``). Slow changes
        (NTP slewing) are followed silently. Returns the step applied (0.0 if none).
        Sources that stamp by the same stepped clock then line up again; a source whose
        clock did not step looks old or new by the step and its samples are judged by the
        skew and age checks as usual.
        """
        offset = float(wall_s) - float(monotonic_s)
        if not math.isfinite(offset):
            return 0.0
        previous, self._clock_offset_s = self._clock_offset_s, offset
        if previous is None:
            return 0.0
        step = offset - previous
        if abs(step) <= self.config.clock_step_threshold_s:
            return 0.0
        n = self._store.n
        self._store.stamp[:n] += step
        self.counters["clock_steps"] += 1
        log.warning("wall clock stepped by %+.3f s: %d track stamps re-based", step, n)
        return step

    def rebase_global(self, rotation: FloatArray, translation: FloatArray) -> int:
        """The autopilot's local origin moved (an EKF reset): ``p' = R p + t``,
        ``v' = R v`` for the tracks whose last measurement came in WGS84 (the receiver
        converted those, so it must keep them in the vehicle's frame); tracks published in
        local NED are left alone (their publisher speaks the vehicle's frame and follows
        the reset with its next message; moving them too would count it twice). Counted
        (``origin_rebases``) and logged; returns the number of tracks moved."""
        moved = self._store.rebase_global(np.asarray(rotation, float),
                                          np.asarray(translation, float))
        self.counters["origin_rebases"] += 1
        log.warning("local origin moved by %s m: %d global tracks re-based",
                    np.round(np.asarray(translation, float), 3).tolist(), moved)
        return moved

    # ---------------------------------------------------------------- ingest
    def ingest(self, m: Measurement, now_s: float) -> Result:
        """Fold one measurement into its track (creating it if new).

        Parameters
        ----------
        m : Measurement
            Normally from the codec (already validated); checked again here.
        now_s : float
            The receive clock, UNIX epoch seconds, for the skew check.

        Returns
        -------
        (accepted, reason) : reason is ``None`` when accepted, else a sentence saying
        why the measurement was not used (and the matching counter was incremented).
        """
        return self.ingest_many((m,), now_s)[0]

    def ingest_many(self, measurements: Sequence[Measurement],
                    now_s: float | Sequence[float]) -> list[Result]:
        """Fold measurements in, in order, as :meth:`ingest` would one by one.

        The filter math runs in batches: each round takes at most one measurement per
        track (the next in order), predicts and updates all of them at once. ``now_s`` is
        one receive time for all, or one per measurement.
        """
        ms = list(measurements)
        nows = [float(now_s)] * len(ms) if isinstance(now_s, int | float) \
            else [float(t) for t in now_s]
        if len(nows) != len(ms):
            raise ValueError(f"{len(ms)} measurements but {len(nows)} receive times")
        results: list[Result | None] = [None] * len(ms)
        pending = []
        for i, m in enumerate(ms):
            refused = precheck(m, nows[i], self.config)
            if refused is None:
                pending.append(i)
            else:
                results[i] = self._reject(*refused)
        while pending:
            this_round, later = one_per_track(ms, pending)
            pending = self._round(ms, this_round, results) + later
        return [r if r is not None else (False, "internal: not processed") for r in results]

    def _reject(self, counter: str, reason: str) -> Result:
        self.counters[counter] += 1
        return False, reason

    def _round(self, ms: list[Measurement], idx: list[int],
               results: list[Result | None]) -> list[int]:
        """One measurement per track: creations first (they may evict), then the updates
        in batches of the same measured derivatives. Returns indices to retry (a track
        evicted by a creation in this round)."""
        st = self._store
        for i in idx:
            if track_key(ms[i]) not in st.row:
                results[i] = self._create(track_key(ms[i]), ms[i])
        groups: dict[tuple[int, ...], list[tuple[int, int]]] = {}
        retry = []
        for i in idx:
            if results[i] is not None:
                continue
            m = ms[i]
            row = st.row.get(track_key(m))
            if row is None:
                retry.append(i)
                continue
            last = float(st.stamp[row])
            if m.stamp_s == last:
                results[i] = self._reject("dropped_duplicate", "duplicate of the update at "
                                          f"stamp {m.stamp_s:.6f}")
            elif m.stamp_s < last:
                results[i] = self._reject("dropped_old", f"stamp {last - m.stamp_s:.3f} s "
                                          "older than the track's last update")
            else:
                groups.setdefault(measured_pattern(m), []).append((i, row))
        doomed: list[int] = []
        for pattern, group in groups.items():
            if len(group) <= _SCALAR_MAX:
                for i, row in group:
                    results[i] = self._update_single(ms[i], pattern, row, doomed)
            else:
                self._update_group(ms, pattern, group, results, doomed)
        if doomed:
            st.remove_rows(np.array(doomed, dtype=np.intp))
            self.counters["deleted"] += len(doomed)
        return retry

    def _update_group(self, ms: list[Measurement], pattern: tuple[int, ...],
                      group: list[tuple[int, int]], results: list[Result | None],
                      doomed: list[int]) -> None:
        cfg, st = self.config, self._store
        idx = [i for i, _ in group]
        rows = np.array([r for _, r in group], dtype=np.intp)
        stamps = np.array([ms[i].stamp_s for i in idx])
        x, p = kalman.predict(st.x[rows], st.p[rows], stamps - st.stamp[rows],
                              cfg.jerk_psd_m2_s5)
        z, r_var = measured_arrays(ms, pattern, idx, cfg)
        x_new, p_new, d2 = kalman.update(x, p, z, r_var, pattern)
        threshold = quantile(cfg.gate_probability, cfg.ndim * len(pattern))
        accept = d2 <= threshold
        tentative = ~st.confirmed[rows]
        st.trials[rows[tentative]] += 1
        for j in np.flatnonzero(~accept).tolist():
            i, row = group[j]
            results[i] = self._gated(ms[i], row, bool(tentative[j]), float(d2[j]), threshold,
                                     doomed)
        ok = rows[accept]
        if ok.size == 0:
            return
        st.x[ok], st.p[ok], st.stamp[ok] = x_new[accept], p_new[accept], stamps[accept]
        st.gated[ok] = 0
        st.hits[rows[accept & tentative]] += 1
        for j in np.flatnonzero(accept).tolist():
            i, row = group[j]
            m = ms[i]
            st.down[row] = m.pos_ned_m[2]
            st.down_var[row] = (m.pos_std_m or cfg.default_pos_std_m) ** 2
            st.from_global[row] = m.from_global
            self._store.set_shape(row, m.shape)  # the latest shape wins
            results[i] = (True, None)
        self.counters["accepted"] += int(ok.size)
        self._confirm(ok)

    def _gated(self, m: Measurement, row: int, tentative: bool, d2: float, threshold: float,
               doomed: list[int]) -> Result:
        """A measurement outside the gate: count it, re-initialise or fail the track."""
        cfg, st = self.config, self._store
        st.gated[row] += 1
        if st.gated[row] >= cfg.max_consecutive_gated:
            self._init_row(row, m)  # the object jumped: start again from here
            self.counters["reinitialised"] += 1
            self.counters["accepted"] += 1
            return True, None
        if tentative and (st.hits[row] + cfg.confirm_n - st.trials[row]) < cfg.confirm_m:
            doomed.append(row)  # can no longer reach M of N
            log.debug("tentative track %s deleted (missed M of N)", st.keys[row])
        return self._reject("rejected_gate", "outside the gate (Mahalanobis d^2 "
                            f"{d2:.1f} > {threshold:.1f})")

    def _update_single(self, m: Measurement, pattern: tuple[int, ...], row: int,
                       doomed: list[int]) -> Result:
        """One measurement in plain floats (bit-equal to the batch path, much cheaper)."""
        cfg, st, n = self.config, self._store, self.config.ndim
        tentative = not st.confirmed[row]
        if tentative:
            st.trials[row] += 1
        z, r = measured_floats(m, pattern, cfg)
        x, p, d2 = kalman.predict_update(st.x[row].tolist(), st.p[row].tolist(),
                                         m.stamp_s - float(st.stamp[row]), z, r, pattern,
                                         cfg.jerk_psd_m2_s5)
        threshold = quantile(cfg.gate_probability, n * len(pattern))
        if d2 > threshold:
            return self._gated(m, row, tentative, d2, threshold, doomed)
        st.x[row], st.p[row], st.stamp[row] = x, p, m.stamp_s
        st.gated[row] = 0
        st.down[row], st.down_var[row] = m.pos_ned_m[2], r[0]
        st.from_global[row] = m.from_global
        self._store.set_shape(row, m.shape)
        self.counters["accepted"] += 1
        if tentative:
            st.hits[row] += 1
            if st.hits[row] >= cfg.confirm_m:
                st.confirmed[row] = True
                self.counters["confirmed"] += 1
        return True, None

    def _confirm(self, rows: np.ndarray) -> None:
        st = self._store
        new = rows[~st.confirmed[rows] & (st.hits[rows] >= self.config.confirm_m)]
        if new.size:
            st.confirmed[new] = True
            self.counters["confirmed"] += int(new.size)

    def _init_row(self, row: int, m: Measurement) -> None:
        """A track's state from its first measurement (new, or re-initialised)."""
        self._store.init_row(row, m, self.config)
        self._confirm(np.array([row], dtype=np.intp))

    def _create(self, key: TrackKey, m: Measurement) -> Result:
        cfg, st = self.config, self._store
        if m.role == "goal":
            goals = int(np.count_nonzero(st.role[:st.n] == GOAL))
            if goals >= self._goal_quota:
                return self._reject("rejected_full", f"goal track quota full ({goals} goal "
                                    "tracks); new goal track refused")
        if st.n >= cfg.max_tracks:
            refusal = self._make_room(m)
            if refusal is not None:
                return self._reject("rejected_full", refusal)
        row = st.add(key)
        self.counters["created"] += 1
        self.counters["accepted"] += 1
        self._init_row(row, m)
        return True, None

    def _make_room(self, m: Measurement) -> str | None:
        """Evict one obstacle for ``m`` if it is the less threatening; else the refusal."""
        st, cfg = self._store, self.config
        victim, reason = choose_victim(st, m, self._vehicle_pos, self._vehicle_vel, cfg)
        if victim is None:
            return reason
        self.counters["evicted"] += 1
        evicted = self.counters["evicted"]
        level = logging.WARNING if evicted == 1 or evicted % 1000 == 0 else logging.DEBUG
        log.log(level, "track table full: evicted %s for %s (%s; %d evictions so far)",
                st.keys[victim], track_key(m), reason, evicted)
        st.swap_remove(victim)
        return None

    # ---------------------------------------------------------------- output
    def prune(self, t_s: float) -> int:
        """Delete the tracks not updated for ``delete_after_s`` at ``t_s``; their count."""
        st = self._store
        expired = np.flatnonzero(t_s - st.stamp[:st.n] > self.config.delete_after_s)
        if expired.size:
            st.remove_rows(expired)
            self.counters["deleted"] += int(expired.size)
            log.debug("%d tracks deleted (no update for %.1f s)", expired.size,
                      self.config.delete_after_s)
        return int(expired.size)

    def snapshot(self, t_s: float) -> TrackSnapshot:
        """Every live track predicted to ``t_s`` as stacked arrays (see TrackSnapshot).

        Reading changes nothing: any time, in any order, gives the same answers; expired
        tracks are included until :meth:`prune` deletes them.
        """
        return build_snapshot(self._store, self.config, t_s)

    def estimates(self, t_s: float) -> list[TrackEstimate]:
        """Compatibility: :meth:`prune` then one :class:`TrackEstimate` per track.

        The daemon's tick (``companion/service.py``), ``tracks echo --estimate`` and
        ``bench/compute.py`` still call this; new code uses :meth:`prune` +
        :meth:`snapshot` and the converters in :mod:`apf_mav.estimation.convert`.
        """
        self.prune(t_s)
        return build_estimates(self._store, self.config, self.snapshot(t_s))

    def track_state(self, key: TrackKey) -> tuple[FloatArray, FloatArray] | None:
        """The filter state of the track ``(source_key, role, id)`` at its last update, in
        filterpy's full layout (x (3 ndim,), P (3 ndim, 3 ndim)), or None if absent."""
        row = self._store.row.get(key)
        if row is None:
            return None
        return kalman.to_full(self._store.x[row], self._store.p[row])

