"""Building a :class:`TrackSnapshot` from the table's arrays (vectorised, no per-track
objects), and the per-track :class:`TrackEstimate` list of the compatibility API."""

from __future__ import annotations

import numpy as np

from apf_mav.estimation import kalman
from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.store import TrackStore
from apf_mav.estimation.types import ROLE_NAMES, STATUS_NAMES, TrackEstimate, TrackSnapshot

_ROLES = np.array(ROLE_NAMES)
_STATUS = np.array(STATUS_NAMES)


def build_snapshot(st: TrackStore, cfg: EstimationConfig, t_s: float) -> TrackSnapshot:
    """Every live row of ``st`` predicted to ``t_s``."""
    n, k = st.n, cfg.ndim
    if n == 0:
        return TrackSnapshot.empty(t_s)
    age = t_s - st.stamp[:n]
    x = kalman.predict_mean(st.x[:n], age)
    var = kalman.predict_position_variance(st.p[:n], age, cfg.jerk_psd_m2_s5)
    sigma = np.sqrt(np.maximum(var, 0.0))
    pos, vel, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    pos[:, :k], vel[:, :k], acc[:, :k] = x[:, :, 0], x[:, :, 1], x[:, :, 2]
    if k == 2:
        pos[:, 2] = st.down[:n]
    status = np.where(age > cfg.coast_after_s, 2, st.confirmed[:n].astype(np.int8))
    return TrackSnapshot(
        t_s=float(t_s), ids=st.ids[:n].copy(), roles=_ROLES[st.role[:n]],
        source_keys=st.sources[:n].copy(), pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc,
        pos_sigma_m=sigma, radius_m=st.base_radius[:n] + cfg.k_sigma * sigma,
        polygons=st.polygons[:n].copy(), has_polygons=bool(st.is_polygon[:n].any()),
        status=_STATUS[status], age_s=age)


def build_estimates(st: TrackStore, cfg: EstimationConfig,
                    snap: TrackSnapshot) -> list[TrackEstimate]:
    """One TrackEstimate per snapshot row (the old list API; costs an object per track)."""
    n = len(snap)
    cov = np.zeros((n, 3, 3))
    var = snap.pos_sigma_m ** 2
    for axis in range(3):
        cov[:, axis, axis] = var
    if cfg.ndim == 2:
        cov[:, 2, 2] = st.down_var[:n]
    return [TrackEstimate(track_id=snap.ids[i], role=snap.roles[i].item(), stamp_s=snap.t_s,
                          pos_ned_m=snap.pos_ned_m[i], vel_ned_m_s=snap.vel_ned_m_s[i],
                          acc_ned_m_s2=snap.acc_ned_m_s2[i], pos_cov=cov[i],
                          status=snap.status[i].item(), radius_m=float(snap.radius_m[i]),
                          polygon=snap.polygons[i], age_s=float(snap.age_s[i]),
                          source_key=snap.source_keys[i])
            for i in range(n)]
