"""The loop's pure parts: deadline scheduling (no drift, overruns counted and skipped), the
rate meter, the setpoint vectors (hand-derived), status and command parsing."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from apf_mav.companion.engagement import Setpoint
from apf_mav.companion.loop import DeadlineScheduler, Every, RateMeter
from apf_mav.companion.setpoints import VehicleGeometry, hold_altitude_vz, setpoint_vectors
from apf_mav.companion.status import StatusInputs, status_message
from apf_mav.core.planner import PlanStep

pytestmark = pytest.mark.unit


class FakeClock:
    """A clock that only moves when told to; ``wait`` advances it (a real Event's API)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class ClockEvent(threading.Event):
    def __init__(self, clock: FakeClock) -> None:
        super().__init__()
        self.clock = clock
        self.waits: list[float] = []

    def wait(self, timeout: float | None = None) -> bool:
        assert timeout is not None
        self.waits.append(timeout)
        self.clock.t += timeout
        return False


def test_deadlines_do_not_drift_with_the_tick_time() -> None:
    clock = FakeClock()
    ev = ClockEvent(clock)
    s = DeadlineScheduler(20.0, clock=clock, wake=ev)
    starts = []
    for _ in range(100):
        info = s.wait()
        starts.append(info.started_s)
        clock.t += 0.013  # the tick's own work: 13 ms
    # every tick starts on the 50 ms grid: next_deadline += period, never now + period
    assert np.allclose(np.diff(starts), 0.05, atol=1e-9)
    assert starts[-1] - starts[0] == pytest.approx(99 * 0.05)
    assert np.allclose(ev.waits, 0.05 - 0.013, atol=1e-9)
    assert s.overruns == 0 and s.skipped == 0


def test_overrun_is_counted_and_missed_deadlines_skipped() -> None:
    clock = FakeClock()
    ev = ClockEvent(clock)
    s = DeadlineScheduler(10.0, clock=clock, wake=ev)
    first = s.wait()
    clock.t += 0.35  # a 350 ms tick: deadlines at +0.1, +0.2, +0.3 are passed
    late = s.wait()
    # it runs at once for the +0.3 deadline; +0.1 and +0.2 are skipped, not burst through
    assert s.overruns == 1 and late.skipped == 2 and s.skipped == 2
    assert late.deadline_s == pytest.approx(first.deadline_s + 0.3)
    assert late.started_s == pytest.approx(first.started_s + 0.35)
    nxt = s.wait()
    assert nxt.started_s == pytest.approx(first.started_s + 0.4)  # back on the grid
    clock.t += 0.12  # a tick just over one period: an overrun, nothing skipped
    again = s.wait()
    assert s.overruns == 2 and again.skipped == 0
    assert again.started_s == pytest.approx(nxt.started_s + 0.12)


def test_rate_meter_and_every() -> None:
    m = RateMeter(window_s=1.0)
    for k in range(41):
        m.tick(k * 0.05)
    assert m.rate_hz() == pytest.approx(20.0)
    e = Every(1.0)
    due = [t for t in np.arange(0.0, 5.0, 0.05) if e.due(float(t))]
    assert len(due) == 5 and due[0] == 0.0
    with pytest.raises(ValueError, match="rate_hz"):
        DeadlineScheduler(0.0)


COPTER_2D = VehicleGeometry(ndim=2, multicopter=True, hold_alt_m=5.0, altitude_gain_1_s=1.0,
                            max_climb_m_s=1.0, accel_feedforward=True)
ROVER = VehicleGeometry(ndim=2, multicopter=False, hold_alt_m=5.0, altitude_gain_1_s=1.0,
                        max_climb_m_s=1.0, accel_feedforward=False)


def plan(vel: list[float], acc: list[float]) -> PlanStep:
    return PlanStep(vel_cmd_m_s=np.array(vel), acc_cmd_m_s2=np.array(acc),
                    force_n=np.array(acc) * 10, robot_acc_m_s2=np.array(acc), repulsing=0,
                    min_clearance_m=float("inf"), mode="field", converged=True)


def test_altitude_hold_is_a_clipped_proportional_loop() -> None:
    # z_ref = -5: at z = -4.6 (0.4 m low) climb at 0.4 m/s (NED: -0.4); far below: clipped
    assert hold_altitude_vz(COPTER_2D, -4.6) == pytest.approx(-0.4)
    assert hold_altitude_vz(COPTER_2D, 0.0) == -1.0
    assert hold_altitude_vz(COPTER_2D, -7.0) == 1.0


def test_setpoint_vectors() -> None:
    pos = np.array([1.0, 2.0, -4.5])
    vel, acc = setpoint_vectors(Setpoint.FIELD, plan([1.5, -0.5], [0.2, 0.1]), pos,
                                COPTER_2D) or (None, None)
    assert vel.tolist() == [1.5, -0.5, pytest.approx(-0.5)]
    assert acc is not None and acc.tolist() == [0.2, 0.1, 0.0]
    vel, acc = setpoint_vectors(Setpoint.FIELD, plan([1.5, -0.5], [0.2, 0.1]), pos,
                                ROVER) or (None, None)
    assert vel.tolist() == [1.5, -0.5, 0.0] and acc is None  # never acceleration
    vel, acc = setpoint_vectors(Setpoint.CLIMB, None, np.zeros(3), COPTER_2D) or (None, None)
    assert vel.tolist() == [0.0, 0.0, -1.0] and acc is None
    vel, acc = setpoint_vectors(Setpoint.ZERO, None, pos, COPTER_2D) or (None, None)
    assert vel.tolist() == [0.0, 0.0, 0.0] and acc is None
    assert setpoint_vectors(Setpoint.NONE, None, pos, COPTER_2D) is None
    with pytest.raises(ValueError, match="needs this tick's plan"):
        setpoint_vectors(Setpoint.FIELD, None, pos, COPTER_2D)
    with pytest.raises(ValueError, match="non-finite"):
        setpoint_vectors(Setpoint.FIELD, plan([float("nan"), 0.0], [0.0, 0.0]), pos,
                         COPTER_2D)


def test_status_message_is_json_without_nan() -> None:
    s = StatusInputs(vehicle="uav1", stamp_s=1.0, state="ENGAGED", state_since_s=0.5,
                     failsafe_reason=None, mode="OFFBOARD", armed=True, target_rate_hz=20.0,
                     measured_rate_hz=19.96, ticks=100, overruns=1, skipped=2, goal_tracks=1,
                     obstacle_tracks=2, fleet_tracks=0, rejected={"codec": 3},
                     estimation={"accepted": 5}, goal_age_s=0.02,
                     distance_to_goal_m=float("nan"), min_clearance_m=float("inf"),
                     setpoints_sent=90, position_ned_m=[0.0, 0.0, -5.0],
                     velocity_ned_m_s=None, planner_mode="field")
    body = json.loads(status_message(s))
    assert body["schema"] == "apf-mav/status/1" and body["state"] == "ENGAGED"
    assert body["loop"] == {"rate_hz": 20.0, "measured_rate_hz": 19.96, "ticks": 100,
                            "overruns": 1, "skipped": 2, "stalls": 0,
                            "catchup_skipped": 0, "early": 0}
    assert body["distance_to_goal_m"] is None and body["min_clearance_m"] is None
    assert body["tracks"] == {"goal": 1, "obstacles": 2, "fleet": 0}


def test_3d_plan_flies_its_own_vertical_velocity() -> None:
    geom = VehicleGeometry(ndim=3, multicopter=True, hold_alt_m=5.0, altitude_gain_1_s=1.0,
                           max_climb_m_s=1.0, accel_feedforward=True)
    out = setpoint_vectors(Setpoint.FIELD, plan([1.0, 2.0, -0.5], [0.1, 0.2, 0.3]),
                           np.array([0.0, 0.0, -9.0]), geom)
    assert out is not None
    assert out[0].tolist() == [1.0, 2.0, -0.5]  # no altitude hold in 3-D
    assert out[1] is not None and out[1].tolist() == [0.1, 0.2, 0.3]
