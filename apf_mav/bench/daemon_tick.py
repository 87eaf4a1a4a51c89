"""The daemon's own tick, timed: :class:`apf_mav.companion.tick.Tick` as ``apf-mav run``
steps it, plus the MAVLink encode of its setpoint.

:class:`FullTick` builds a real :class:`~apf_mav.companion.tick.Tick` from a companion
config (PX4 multicopter, 3-D, default planner with its implicit scheme), fills its track
table with ``n_obstacles`` confirmed sphere obstacles (moving, 10-60 m away in random
directions, so none repulses unless the scenario says so; the nearest ones inside the
influence range with ``near``) and one goal, puts the engagement machine in ENGAGED, and
then each call is one tick exactly as online, 20 ms after the tracks' last updates (the
scope of issue 13's measurement and of the naive yardstick's tick, whose filters also
run every tick): every track predicted to the tick time in one snapshot, the planner's
goal and obstacles, the plan, the machine's step, the setpoint, and its MAVLink 2
SET_POSITION_TARGET_LOCAL_NED encoded with pymavlink (velocity and acceleration, as the
link sends it). The track updates themselves (decode, Kalman update) are timed on their
own (``decode_us``, ``kf_update_us``, the ingest rate).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

T0_S = 1_800_000_000.0
DT_S = 0.02
OBSTACLE_KEY = "apf/world/obstacles/bench"


class FullTick:
    """One daemon tick per call (see the module docstring); ``near`` obstacles are placed
    2-4 m ahead of the vehicle so the repulsion, and the implicit solve, are active."""

    def __init__(self, n_obstacles: int, near: int = 2, seed: int = 7) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        from apf_mav.companion.config import config_from_dict
        from apf_mav.companion.engagement import State
        from apf_mav.companion.tick import Tick
        from apf_mav.estimation import Measurement

        cfg = config_from_dict({
            "vehicle": {"name": "bench", "dialect": "px4", "type": "multicopter", "ndim": 3},
            "engage": {"mode": "auto"}, "loop": {"rate_hz": 1.0 / DT_S},
            "estimation": {"max_tracks": max(1000, n_obstacles + 1)},
            "status": {"fleet_subscribe": False, "fleet_publish": False}}, env={})
        self.tick = Tick(cfg)
        rng = np.random.default_rng(seed)
        direction = rng.normal(size=(n_obstacles, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        dist = rng.uniform(10.0, 60.0, n_obstacles)
        k = min(near, n_obstacles)
        direction[:k] = [1.0, 0.0, 0.0]
        dist[:k] = rng.uniform(2.0, 4.0, k)
        self._pos = np.array([0.0, 0.0, -10.0]) + direction * dist[:, None]
        self._vel = rng.uniform(-1.0, 1.0, (n_obstacles, 3))
        self._vel[:k] = [-1.0, 0.0, 0.0]  # closing on the vehicle
        table = self.tick.intake.table
        stamp = T0_S
        for step in range(table.config.confirm_n):
            stamp = T0_S + 0.1 * step
            table.ingest_many([Measurement(f"o{i}", "obstacle", stamp,
                                           self._pos[i] + self._vel[i] * 0.1 * step,
                                           vel_ned_m_s=self._vel[i].copy(), pos_std_m=0.1,
                                           shape=("sphere", 0.5), source_key=OBSTACLE_KEY)
                               for i in range(n_obstacles)], stamp)
            table.ingest(Measurement("goal", "goal", stamp, np.array([20.0, 5.0, -10.0]),
                                     vel_ned_m_s=np.array([0.5, 0.0, 0.0]), pos_std_m=0.1,
                                     vel_std_m_s=0.1, source_key=self.tick.goal_key), stamp)
        self.tick.intake.last_goal_s = stamp
        self._wall = stamp + DT_S
        self._k = 0
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
        self._frame = mavlink2.MAV_FRAME_LOCAL_NED
        self.tick.machine.state = dataclasses.replace(self.tick.machine.state,
                                                      state=State.ENGAGED, since_s=0.0)

    def inputs(self) -> Any:
        from apf_mav.companion.clock import ClockReading
        from apf_mav.companion.loop import TickInfo
        from apf_mav.companion.sources import Drained
        from apf_mav.companion.tick import TickInputs
        from apf_mav.io.mavlink.types import Telemetry

        self._k += 1
        mono = 100.0 + self._k * DT_S
        tel = Telemetry(time_s=mono - 0.005, pos_ned_m=np.array([0.0, 0.0, -10.0]),
                        vel_ned_m_s=np.array([0.5, 0.0, 0.0]), armed=True, mode="OFFBOARD",
                        custom_mode=393216, landed=False, dialect="px4",
                        vehicle="multicopter", mav_type=2, sysid=1, compid=1,
                        heartbeat_age_s=0.2, position_age_s=0.005)
        return TickInputs(TickInfo(self._k, mono, mono, 0), ClockReading(mono, self._wall),
                          Drained(), tel, True)

    def __call__(self, _k: int, inputs: Any = None) -> bytes:
        out = self.tick.step(inputs if inputs is not None else self.inputs())
        sp = out.setpoint
        if sp is None or out.plan is None:
            raise RuntimeError(f"the benchmark tick did not fly the field "
                               f"({out.decision.state.value}, {out.decision.reason})")
        v, a = sp.vel_ned_m_s, sp.acc_ned_m_s2 if sp.acc_ned_m_s2 is not None else np.zeros(3)
        msg = self._mav.set_position_target_local_ned_encode(
            (20 * self._k) & 0xFFFFFFFF, 1, 1, self._frame, 3079, 0.0, 0.0, 0.0,
            float(v[0]), float(v[1]), float(v[2]), float(a[0]), float(a[1]), float(a[2]),
            0.0, 0.0)
        return bytes(msg.pack(self._mav))


def timed_full_tick(n_obstacles: int, reps: int) -> list[float]:
    """Microseconds per call of :class:`FullTick`, inputs built outside the timing."""
    import gc
    import time

    tick = FullTick(n_obstacles)
    out: list[float] = []
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for k in range(reps):
            inp = tick.inputs()
            t0 = time.perf_counter_ns()
            tick(k, inp)
            out.append((time.perf_counter_ns() - t0) / 1000.0)
    finally:
        if gc_was:
            gc.enable()
    return out
