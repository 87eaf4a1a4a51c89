"""Which track a full table gives up for a new one (issue 12 item 6).

The policy, and why:

- **Threat = closest approach.** Each obstacle's threat distance is its smallest
  distance to the vehicle within ``evict_horizon_s`` (both moving at their estimated
  velocities, the track from its last update), minus its radius (sphere radius or
  polygon circumradius). Small = threatening. This is what the planner needs first: a
  real obstacle 2 m ahead always beats fakes kept alive far away, and a fast object
  closing from afar counts by where it will be, not where it is.
- **Evict only for a bigger threat.** A new obstacle evicts the obstacle with the largest
  threat distance if that is larger than its own; otherwise the new one is refused. A
  flood of far-away ids therefore churns among itself and never displaces the close
  tracks.
- **Goals are never evicted by obstacles**, and are capped (``max_goal_tracks``) so that
  goal ids cannot take the table; a new goal (under the cap) evicts the least
  threatening obstacle.
- **No per-source quota.** The convention is one Zenoh key per obstacle
  (``apf/world/obstacles/<id>``), so a key-based quota cannot tell one hostile
  publisher from many honest ones; closeness to the vehicle is what matters for safety.
- **Before the vehicle's position is known** (no telemetry yet): the stalest obstacle is
  evicted if it is coasting (no update for ``coast_after_s``), else the new track is
  refused.
"""

from __future__ import annotations

import numpy as np

from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.store import OBSTACLE, TrackStore
from apf_mav.estimation.types import FloatArray, Measurement


def threat_distance(rel_pos: FloatArray, rel_vel: FloatArray, reach: FloatArray,
                    horizon_s: float) -> FloatArray:
    """Closest approach within ``[0, horizon_s]`` of ``rel_pos + rel_vel t``, minus reach.

    ``rel_pos``, ``rel_vel`` (m, k); ``reach`` (m,). Vectorised.
    """
    vv = np.einsum("ij,ij->i", rel_vel, rel_vel)
    rv = np.einsum("ij,ij->i", rel_pos, rel_vel)
    t = np.clip(-rv / np.maximum(vv, 1e-12), 0.0, horizon_s)
    closest = rel_pos + rel_vel * t[:, None]
    return np.sqrt(np.einsum("ij,ij->i", closest, closest)) - reach


def _reach_of(m: Measurement) -> float:
    if m.shape is None:
        return 0.0
    if m.shape[0] == "sphere":
        return float(m.shape[1])
    verts = np.asarray(m.shape[1], dtype=float)
    return float(np.sqrt(np.max(np.sum(verts**2, axis=1))))


def choose_victim(st: TrackStore, m: Measurement, vehicle_pos: FloatArray | None,
                  vehicle_vel: FloatArray, cfg: EstimationConfig) -> tuple[int | None, str]:
    """(row to evict, why) or (None, the reason ``m`` is refused)."""
    n, k = st.n, cfg.ndim
    rows = np.flatnonzero(st.role[:n] == OBSTACLE)
    full = f"track table full ({cfg.max_tracks} tracks)"
    if rows.size == 0:
        return None, f"{full} of goal tracks; new track refused"
    if vehicle_pos is None:
        oldest = int(rows[np.argmin(st.stamp[rows])])
        age = m.stamp_s - float(st.stamp[oldest])
        if age > cfg.coast_after_s:
            return oldest, f"stalest obstacle, {age:.1f} s without update (vehicle unknown)"
        return None, (f"{full}, vehicle position unknown and no obstacle is coasting; new "
                      "track refused")
    kept = threat_distance(st.x[rows, :, 0] - vehicle_pos[:k],
                           st.x[rows, :, 1] - vehicle_vel[:k], st.reach[rows],
                           cfg.evict_horizon_s)
    far = int(np.argmax(kept))
    vel = m.vel_ned_m_s[:k] if m.vel_ned_m_s is not None else np.zeros(k)
    mine = float(threat_distance((m.pos_ned_m[:k] - vehicle_pos[:k])[None, :],
                                 (vel - vehicle_vel[:k])[None, :],
                                 np.array([_reach_of(m)]), cfg.evict_horizon_s)[0])
    if m.role == "goal" or kept[far] > mine:
        return int(rows[far]), (f"least threatening obstacle at {kept[far]:.1f} m, new one "
                                f"at {mine:.1f} m")
    return None, (f"{full}; every obstacle kept comes within {kept[far]:.1f} m of the "
                  f"vehicle, this one {mine:.1f} m; new track refused")
