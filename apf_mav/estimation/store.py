"""The track table's storage: every track's filter state and bookkeeping in stacked arrays.

Rows ``0 .. n-1`` are live, densely packed (no holes): deleting row i moves the last row
into it (``swap_remove``), so every batch operation works on plain slices. Capacity
grows by doubling up to ``max_rows``; nothing is allocated per track on the hot path
besides the row's id and key strings, which the measurement already holds.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.kalman import ORDER
from apf_mav.estimation.types import FloatArray, Measurement, ObjectArray, Shape

TrackKey = tuple[str | None, str, str]  # (source key, role, id)
GOAL, OBSTACLE = 0, 1


class TrackStore:
    """Column arrays, one row per track (internal to :class:`TrackTable`).

    ``x (cap, ndim, 3)`` per-axis state ``[p, v, a]`` at ``stamp``; ``p (cap, 3, 3)`` the
    per-axis covariance block shared by all axes; ``stamp`` last accepted measurement
    time; ``down``/``down_var`` the last measured down position and its variance (2-D
    mode reports them); ``base_radius`` the sphere radius; ``reach`` the radius used for
    eviction (sphere radius or polygon circumradius); ``confirmed``, ``hits``,
    ``trials``, ``gated`` the M-of-N and gating counts; ``role`` GOAL/OBSTACLE;
    ``from_global`` the last measurement was converted from WGS84;
    ``ids``, ``sources``, ``polygons``, ``keys`` object columns.
    """

    def __init__(self, ndim: int, max_rows: int) -> None:
        self.ndim = ndim
        self.max_rows = max_rows
        self.n = 0
        self.row: dict[TrackKey, int] = {}
        self._alloc(min(max_rows, 64))

    def _alloc(self, cap: int) -> None:
        old_n = self.n
        fresh: dict[str, npt.NDArray[np.generic]] = {
            "x": np.zeros((cap, self.ndim, ORDER)), "p": np.zeros((cap, ORDER, ORDER)),
            "stamp": np.zeros(cap), "down": np.zeros(cap), "down_var": np.zeros(cap),
            "base_radius": np.zeros(cap), "reach": np.zeros(cap),
            "confirmed": np.zeros(cap, dtype=bool), "is_polygon": np.zeros(cap, dtype=bool),
            "from_global": np.zeros(cap, dtype=bool),
            "hits": np.zeros(cap, dtype=np.int32), "trials": np.zeros(cap, dtype=np.int32),
            "gated": np.zeros(cap, dtype=np.int32), "role": np.zeros(cap, dtype=np.int8),
            "ids": np.empty(cap, dtype=object), "sources": np.empty(cap, dtype=object),
            "polygons": np.empty(cap, dtype=object), "keys": np.empty(cap, dtype=object),
        }
        for name, arr in fresh.items():
            if old_n:
                arr[:old_n] = getattr(self, name)[:old_n]
            setattr(self, name, arr)
        self.cap = cap

    # typed views of the columns (set in _alloc)
    x: FloatArray
    p: FloatArray
    stamp: FloatArray
    down: FloatArray
    down_var: FloatArray
    base_radius: FloatArray
    reach: FloatArray
    confirmed: npt.NDArray[np.bool_]
    is_polygon: npt.NDArray[np.bool_]
    from_global: npt.NDArray[np.bool_]
    hits: npt.NDArray[np.int32]
    trials: npt.NDArray[np.int32]
    gated: npt.NDArray[np.int32]
    role: npt.NDArray[np.int8]
    ids: ObjectArray
    sources: ObjectArray
    polygons: ObjectArray
    keys: ObjectArray

    def add(self, key: TrackKey) -> int:
        """A new row for ``key`` (the caller fills it); the table checks capacity first."""
        if self.n == self.cap:
            self._alloc(min(self.max_rows, 2 * self.cap))
        i = self.n
        self.n += 1
        self.row[key] = i
        self.keys[i] = key
        self.sources[i], role, self.ids[i] = key
        self.role[i] = GOAL if role == "goal" else OBSTACLE
        return i

    def swap_remove(self, i: int) -> None:
        """Delete row i by moving the last row into it."""
        last = self.n - 1
        del self.row[self.keys[i]]
        if i != last:
            for name in ("x", "p", "stamp", "down", "down_var", "base_radius", "reach",
                         "confirmed", "is_polygon", "from_global", "hits", "trials", "gated",
                         "role", "ids", "sources", "polygons", "keys"):
                col = getattr(self, name)
                col[i] = col[last]
            self.row[self.keys[i]] = i
        self.keys[last] = self.ids[last] = self.sources[last] = self.polygons[last] = None
        self.n = last

    def remove_rows(self, rows: npt.NDArray[np.intp]) -> None:
        """Delete several rows (any order): highest first, so no pending index moves."""
        for i in sorted(rows.tolist(), reverse=True):
            self.swap_remove(int(i))

    def set_shape(self, row: int, shape: Shape) -> None:
        """The row's shape columns from a measurement's shape (the latest shape wins)."""
        st = self
        if shape is not None and shape[0] == "polygon" and isinstance(shape[1], np.ndarray):
            st.polygons[row], st.is_polygon[row] = shape[1], True
            st.base_radius[row] = 0.0
            st.reach[row] = float(np.sqrt(np.max(np.sum(shape[1] ** 2, axis=1))))
        else:
            radius = float(shape[1]) if shape is not None and shape[0] == "sphere" else 0.0
            st.polygons[row], st.is_polygon[row] = None, False
            st.base_radius[row] = st.reach[row] = radius

    def init_row(self, row: int, m: Measurement, cfg: EstimationConfig) -> None:
        """A row's filter state and counts from its first measurement (confirmation, which
        counts, is the table's)."""
        st, n = self, cfg.ndim
        pos_var = (m.pos_std_m or cfg.default_pos_std_m) ** 2
        x = st.x[row]
        x[:] = 0.0
        x[:, 0] = m.pos_ned_m[:n]
        if m.vel_ned_m_s is not None:
            x[:, 1] = m.vel_ned_m_s[:n]
            vel_var = (m.vel_std_m_s or cfg.default_vel_std_m_s) ** 2
        else:
            vel_var = cfg.init_vel_std_m_s ** 2
        if m.acc_ned_m_s2 is not None:
            x[:, 2] = m.acc_ned_m_s2[:n]
            acc_var = cfg.default_acc_std_m_s2 ** 2
        else:
            acc_var = cfg.init_acc_std_m_s2 ** 2
        st.p[row] = np.diag([pos_var, vel_var, acc_var])
        st.stamp[row] = m.stamp_s
        st.down[row], st.down_var[row] = m.pos_ned_m[2], pos_var
        st.confirmed[row] = False
        st.hits[row] = st.trials[row] = 1
        st.gated[row] = 0
        st.from_global[row] = m.from_global
        self.set_shape(row, m.shape)

    def rebase_global(self, rotation: FloatArray, translation: FloatArray) -> int:
        """Move the rows converted from WGS84 into a new local frame: positions
        ``p' = R p + t``, velocities and accelerations ``R v``; the down position of a
        2-D row (``down``) likewise. The covariance block is unchanged: it is the same on
        every axis (``I (x) P1``), which a rotation of the axes leaves as it is. Returns
        the number of rows moved."""
        rows = np.flatnonzero(self.from_global[:self.n])
        if rows.size == 0:
            return 0
        n = self.ndim
        x = self.x[rows]                              # (k, ndim, 3): per axis [p, v, a]
        pos = np.zeros((rows.size, 3))
        pos[:, :n] = x[:, :, 0]
        if n == 2:
            pos[:, 2] = self.down[rows]
        pos = pos @ rotation.T + translation
        r = rotation[:n, :n]
        x[:, :, 0] = pos[:, :n]
        x[:, :, 1] = x[:, :, 1] @ r.T
        x[:, :, 2] = x[:, :, 2] @ r.T
        self.x[rows] = x
        self.down[rows] = pos[:, 2]
        return int(rows.size)
