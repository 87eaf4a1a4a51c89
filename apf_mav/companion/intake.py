"""The tick's intake: drained samples -> codec -> track table, and one estimate per tick.

:class:`TrackIntake` applies the key/role policy (goal tracks only from this vehicle's
goal key, fleet keys carry obstacles, our own fleet key is ignored), counts what it does
not use, parses operator commands, and :meth:`TrackIntake.view` predicts the table to the
tick time **once**, giving the planner's inputs (:class:`TrackView`).

``view`` is the only reader of the table: one explicit ``prune`` and one ``snapshot`` per
tick (stacked arrays, no object per track), turned into the planner's goal and obstacles
by :mod:`apf_mav.estimation.convert`. ``ingest`` coalesces by track id (an obstacle's
newest sample of the tick; a goal's samples all, in stamp order) and ingests the rest in
one batch; the drain before it is bounded by the track source.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apf_mav.companion.authority import CommandAuthority
from apf_mav.companion.commands import decode_command
from apf_mav.companion.goal_gate import GoalGate, GoalSection
from apf_mav.companion.sources import Received
from apf_mav.core.planner import Obstacles, TargetState
from apf_mav.estimation import Measurement, TrackTable
from apf_mav.estimation.convert import goal_target, newest_goal, snapshot_obstacles
from apf_mav.estimation.geodetic import GeoFrame, GeoOrigin
from apf_mav.io.codec import CodecLimits, decode

log = logging.getLogger(__name__)

REJECT_KINDS = ("codec", "role", "goal", "table", "command", "unauthorized", "telemetry", "held")
COUNT_KINDS = ("accepted", "coalesced", "own")
_REFUSE_ALL = CommandAuthority("acl", False, "no command authority configured")


@dataclass(frozen=True, slots=True)
class TrackView:
    """The tracks as the planner sees them at ``t_s`` (UNIX epoch s), built once a tick.

    ``goal``: this vehicle's newest goal track as the planner's target (None if none);
    ``goal_pos_ned_m``: its (3,) position; ``obstacles``: world obstacles and the other
    vehicles' fleet states; the counts are what the status reports.
    """

    t_s: float
    goal: TargetState | None
    goal_pos_ned_m: np.ndarray | None
    obstacles: Obstacles
    goal_tracks: int
    obstacle_tracks: int
    fleet_tracks: int


class TrackIntake:
    """Samples -> track table with the key/role policy and counters.

    ``rejected`` counts samples not used, by kind (``codec``, ``role``, ``goal`` (held
    back by the goal gate), ``table``, ``command`` (malformed), ``unauthorized`` (a
    command while nobody is authorised to send one), ``held`` (a global track before the
    vehicle's origin, or home altitude, is known); ``telemetry`` is counted by the
    tick); ``last_goal_s`` is the stamp (UNIX s) of the newest goal measurement the table
    accepted. ``authority`` decides whether commands are taken at all
    (:mod:`apf_mav.companion.authority`; default: none are); ``goal_gate`` holds back
    implausible goals (:mod:`apf_mav.companion.goal_gate`). ``goal_keys``: further keys
    that may carry this vehicle's goal (the ROS 2 goal topics); ``geoid_height_m``: for
    ``ellipsoid`` altitudes of global tracks (``[geodetic]``).
    """

    def __init__(self, table: TrackTable, goal_key: str, own_fleet_key: str,
                 fleet_prefix: str, authority: CommandAuthority = _REFUSE_ALL,
                 goal_gate: GoalGate | None = None, goal_keys: frozenset[str] = frozenset(),
                 geoid_height_m: float | None = None) -> None:
        self.table = table
        self.goal_key = goal_key
        self.goal_keys = frozenset({goal_key}) | goal_keys
        self.geo: GeoFrame | None = None  # the vehicle's local frame (global tracks)
        self._geoid_height_m = geoid_height_m
        self.own_fleet_key = own_fleet_key
        self.fleet_prefix = fleet_prefix
        self.authority = authority
        self.goal_gate = goal_gate or GoalGate(GoalSection())
        if not authority.accepts:
            log.warning("operator commands on this vehicle will be refused: %s",
                        authority.detail)
        elif authority.policy == "any":
            log.warning("operator commands accepted from %s", authority.detail)
        # the config's skew budget and max age reach the codec (issue 12 item 9)
        self.limits = CodecLimits.for_estimation(table.config)
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_KINDS, 0)
        #: tracks ``accepted`` by the table, obstacle samples ``coalesced`` into a newer one
        #: of the same track in the same tick, samples of our ``own`` fleet key ignored
        self.counts: dict[str, int] = dict.fromkeys(COUNT_KINDS, 0)
        self.last_goal_s: float | None = None
        self._logged = 0

    def is_fleet(self, key: str | None) -> bool:
        return key is not None and key.startswith(self.fleet_prefix)

    def ingest(self, received: Sequence[Received]) -> None:
        """Decode every sample, coalesce, and fold the survivors into the table
        (receive time = each sample's ``recv_wall_s``).

        Coalescing (issue 12 item 7): of an obstacle track's samples in one tick only the
        newest stamp reaches the filter (the others are counted ``coalesced``), all of them
        in one batch; a goal track's samples all do, one by one in stamp order through the
        goal gate (each is information for its filter).
        """
        ms: list[Measurement] = []
        nows: list[float] = []
        goals: list[tuple[Measurement, str, float]] = []
        newest: dict[tuple[str, str], int] = {}
        counts = self.counts
        for key, payload, recv_s in received:
            if key == self.own_fleet_key:
                counts["own"] += 1
                continue
            for d in decode(payload, recv_s, self.limits, source_key=key, geo=self.geo):
                m = d.measurement
                if m is None:
                    self.reject("held" if d.held else "codec", key, d.reason or "rejected")
                    continue
                if m.role == "goal":
                    if key not in self.goal_keys:
                        self.reject("role", key,
                                    f"goal tracks are taken only from {self.goal_key}")
                        continue
                    goals.append((m, key, recv_s))
                    continue
                at = newest.get((key, m.track_id))
                if at is not None:
                    counts["coalesced"] += 1
                    if m.stamp_s >= ms[at].stamp_s:  # ties: the later arrival
                        ms[at], nows[at] = m, recv_s
                    continue
                newest[(key, m.track_id)] = len(ms)
                ms.append(m)
                nows.append(recv_s)
        # the goal's samples one by one, in stamp order (stable: ties keep their arrival
        # order), each through the goal gate (which follows the goal it let through)
        for m, key, recv_s in sorted(goals, key=lambda g: g[0].stamp_s):
            if self._goal_held_back(m, key, recv_s):
                continue
            accepted, reason = self.table.ingest(m, recv_s)
            if not accepted:
                self.reject("table", key, reason or "not accepted")
                continue
            counts["accepted"] += 1
            self.goal_gate.use(m, recv_s)
            # the goal's age is that of its newest measurement (its stamp), so a
            # stale goal brakes within goal_stale_s + one tick of its last sample
            self.last_goal_s = max(self.last_goal_s or -math.inf, m.stamp_s)
        if not ms:
            return
        # the obstacles in one batch, in arrival order
        for m, (accepted, reason) in zip(ms, self.table.ingest_many(ms, nows), strict=True):
            if not accepted:
                self.reject("table", m.source_key or "?", reason or "not accepted")
            else:
                counts["accepted"] += 1

    def _goal_held_back(self, m: Measurement, key: str, now_s: float) -> bool:
        """The goal gate: True (counted as ``goal``) when ``m`` is implausible."""
        reason = self.goal_gate.check(m, now_s)
        if reason is None:
            return False
        self.reject("goal", key, reason)
        return True

    def command(self, received: Sequence[Received]) -> str | None:
        """The newest valid operator command among ``received``; the others are counted."""
        command = None
        for key, payload, _ in received:
            if not self.authority.accepts:
                self.reject("unauthorized", key, f"command refused: {self.authority.detail}")
                continue
            parsed = decode_command(payload)
            if parsed.command is None:
                self.reject("command", key, f"{parsed.reason}: {payload[:80]!r}")
                continue
            log.info("operator command: %s", parsed.command)
            command = parsed.command
        return command

    def goal_age_s(self, now_wall_s: float) -> float | None:
        last = self.last_goal_s
        return None if last is None else max(0.0, now_wall_s - last)

    def set_frame(self, origin: GeoOrigin | None, home_alt_amsl_m: float | None) -> None:
        """The autopilot's local origin (and home altitude) for global tracks, every tick.

        When the origin moved (an EKF reset, or GPS_GLOBAL_ORIGIN replacing the origin
        HOME_POSITION implied), the tracks converted from WGS84 are re-based into the new
        frame first (:meth:`TrackTable.rebase_global`), so they stay where they are on
        the Earth and the next global measurement meets its track.
        """
        old = self.geo
        if origin is None:
            return  # keep the last frame: telemetry may just be late
        if old is not None and not origin.moved_from(old.origin) \
                and old.home_alt_amsl_m == home_alt_amsl_m:
            return
        new = GeoFrame(origin, home_alt_amsl_m, self._geoid_height_m)
        if old is not None and origin.moved_from(old.origin):
            rotation, translation = old.rebase_to(new)
            self.table.rebase_global(rotation, translation)
            self.goal_gate.rebase_global(rotation, translation)
        elif old is None:
            log.info("local origin %.7f, %.7f, %.2f m AMSL (%s): global tracks accepted",
                     origin.lat_deg, origin.lon_deg, origin.alt_amsl_m, origin.source)
        self.geo = new

    def observe_clocks(self, wall_s: float, mono_s: float) -> None:
        """A wall-clock step re-bases the table's stamps and the goal's age with them."""
        step = self.table.observe_clocks(wall_s, mono_s)
        if step:
            self.goal_gate.rebase(step)
        if step and self.last_goal_s is not None:
            self.last_goal_s += step

    def view(self, t_s: float, ndim: int) -> TrackView:
        """The tracks at ``t_s``: the expired ones pruned, then one snapshot."""
        self.table.prune(t_s)
        snap = self.table.snapshot(t_s)
        # goal tracks enter only from goal_keys (ingest's role policy): with more than one
        # goal key (ROS 2 goal topics), the newest of them is the goal
        row = newest_goal(snap, self.goal_key if len(self.goal_keys) == 1 else None)
        obstacle = snap.roles == "obstacle"
        n_obstacles = int(np.count_nonzero(obstacle))
        # per source key, not per track (a thousand tracks come on a few keys)
        per_key = Counter(snap.source_keys[obstacle].tolist())
        fleet_keys = [key for key in per_key if self.is_fleet(key)]
        fleet = sum(per_key[key] for key in fleet_keys)
        # the fleet's vehicles run this filter: cooperative (docs/safety.md, 3.8a)
        from_fleet = (obstacle & np.isin(snap.source_keys, fleet_keys)) if fleet else None
        return TrackView(
            t_s=t_s, goal=None if row is None else goal_target(snap, row, ndim),
            goal_pos_ned_m=None if row is None else snap.pos_ned_m[row].copy(),
            obstacles=snapshot_obstacles(snap, ndim, cooperative=from_fleet),
            goal_tracks=int(np.count_nonzero(snap.roles == "goal")),
            obstacle_tracks=n_obstacles - fleet, fleet_tracks=fleet)

    def reject(self, kind: str, key: str, reason: str) -> None:
        self.rejected[kind] += 1
        self._logged += 1
        if self._logged <= 10 or self._logged % 100 == 0:
            log.warning("%s on %s not used (%s, %d so far): %s",
                        "command" if kind in ("command", "unauthorized") else "track", key, kind,
                        sum(self.rejected.values()), reason)
