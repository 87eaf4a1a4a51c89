"""The simulated vehicle link against the real thing: one command sequence, flown through
the mock autopilot over real UDP (the pymavlink link backend) and through
``sitl.simlink.SimulatedVehicleLink`` on its injected clock.

Shown: the same mode, armed and landed transitions, each in the same order, as heard
through the link (both hear the autopilot through the same telemetry schedule; HEARTBEAT
and EXTENDED_SYS_STATE at 10 Hz so no short mode is missed between samples; the three
are compared as separate sequences, since which of two changes heard in one 50 ms tick
shows first is scheduling, not behaviour), the same command results, and the
same velocity step response: the time to 63 % of a 1 m/s step agrees within 0.15 s and
the velocity 2.5 s after the step within 0.1 m/s (the UDP run's wall-clock scheduling on
a loaded machine is the slack). Also: the simulated link is deterministic for a seed,
and it runs faster than real time (>= 20x, in CPU time, printed).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from typing import Any

import numpy as np
import pytest
from conftest import free_udp_port

from apf_mav.io.mavlink import CommandResult, LinkSettings, connect_link
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig
from sitl.simlink import SimulatedVehicleLink

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

STEP_M_S = 1.0
TICK_S = 0.05  # the driver's loop: 20 Hz, like the companion's


def _config(dialect: str, port: int | None = None) -> AutopilotConfig:
    return AutopilotConfig.model_validate({
        "dialect": dialect, "links": [f"udpout://127.0.0.1:{port or 14540}"],
        "stream_rates_hz": {"HEARTBEAT": 10.0, "EXTENDED_SYS_STATE": 10.0},
        "dynamics": {"model": "autopilot"},
        "params": {"COM_OF_LOSS_T": 0.5} if dialect == "px4" else {"GUID_TIMEOUT": 1.0}})


class Driver:
    """One way of letting time pass: the wall clock (UDP) or the link's own clock."""

    def __init__(self, link: Any, sim: bool) -> None:
        self.link, self.sim = link, sim
        self.seen: dict[str, list[Any]] = {"mode": [], "armed": [], "landed": []}
        self.results: list[str] = []
        self._t0 = self.now()

    def now(self) -> float:
        return float(self.link.now_s) if self.sim else time.monotonic()

    def tick(self) -> None:
        if self.sim:
            self.link.advance(TICK_S)
        else:
            time.sleep(TICK_S)  # the loop's pacing
        t = self.link.telemetry()
        if t is not None:
            for key, value in (("mode", t.mode), ("armed", t.armed), ("landed", t.landed)):
                seq = self.seen[key]
                if not seq or seq[-1] != value:
                    seq.append(value)

    def result(self, fut: Future[CommandResult]) -> CommandResult:
        while not fut.done():
            self.tick()
        res = fut.result()
        self.results.append(res.result_name)
        return res

    def until(self, cond: Callable[[], bool], timeout_s: float, what: str,
              vel: np.ndarray | None = None) -> None:
        end = self.now() + timeout_s
        while not cond():
            assert self.now() < end, f"timed out waiting for {what}; seen {self.seen}"
            if vel is not None:
                self.link.send_velocity(vel)
            self.tick()


def fly(d: Driver, dialect: str) -> list[tuple[float, float]]:
    """Take off, engage, a 1 m/s north step, stop streaming (failsafe), land; returns the
    step response (seconds since the step, north velocity heard)."""
    link = d.link
    d.until(lambda: link.telemetry() is not None and link.telemetry().landed is not None,
            15.0, "telemetry")
    if dialect == "ardupilot":
        assert d.result(link.offboard_start_async()).accepted  # GUIDED first, then arm
    assert d.result(link.arm_async()).accepted
    assert d.result(link.takeoff_async(2.0)).accepted
    d.until(lambda: -link.telemetry().pos_ned_m[2] > 1.9 and link.telemetry().landed is False
            and link.telemetry().mode != "TAKEOFF", 20.0, "takeoff done")
    zero = np.zeros(3)
    for _ in range(5):  # one setpoint, then the switch; asked again if the setpoint was lost
        link.send_velocity(zero)
        fut = link.offboard_start_async()
        while not fut.done():
            link.send_velocity(zero)
            d.tick()
        if d.result(fut).accepted:
            break
    assert d.results[-1] == "ACCEPTED"
    d.until(lambda: link.telemetry().mode in ("OFFBOARD", "GUIDED"), 5.0, "engaged", zero)
    for _ in range(10):  # settle at hover
        link.send_velocity(zero)
        d.tick()
    step = np.array([STEP_M_S, 0.0, 0.0])
    t_step = d.now()
    response = []
    last = None
    while d.now() - t_step < 4.0:
        link.send_velocity(step)
        d.tick()
        tel = link.telemetry()
        if tel.time_s != last:
            last = tel.time_s
            response.append((tel.time_s - t_step, float(tel.vel_ned_m_s[0])))
    # silence: PX4 loses offboard after COM_OF_LOSS_T; ArduPilot stops after GUID_TIMEOUT
    if dialect == "px4":
        d.until(lambda: link.telemetry().mode == "POSCTL", 5.0, "offboard loss")
    else:
        d.until(lambda: abs(link.telemetry().vel_ned_m_s[0]) < 0.05, 10.0, "guided stop")
    assert d.result(link.land_async()).accepted
    d.until(lambda: link.telemetry().landed is True and not link.telemetry().armed, 30.0,
            "landed and disarmed")
    return response


@pytest.fixture
def udp_link(request: pytest.FixtureRequest) -> Iterator[tuple[Any, MockAutopilot]]:
    port = free_udp_port()
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    ap = MockAutopilot(_config(request.param, port)).start()
    try:
        yield link, ap
    finally:
        link.close()
        ap.stop()


def _t63(response: list[tuple[float, float]]) -> float:
    return next(t for t, v in response if v >= 0.632 * STEP_M_S)


def _at(response: list[tuple[float, float]], t_s: float) -> float:
    ts, vs = zip(*response, strict=True)
    return float(np.interp(t_s, ts, vs))


@pytest.mark.parametrize("udp_link", ["px4", "ardupilot"], indirect=True)
def test_same_sequence_same_transitions_and_step_response(
        udp_link: tuple[Any, MockAutopilot], request: pytest.FixtureRequest) -> None:
    dialect = request.node.callspec.params["udp_link"]
    udp = Driver(udp_link[0], sim=False)
    udp_resp = fly(udp, dialect)
    sim = Driver(SimulatedVehicleLink(_config(dialect)), sim=True)
    sim_resp = fly(sim, dialect)
    print(f"{dialect} transitions: {sim.seen}")
    print(f"t63 udp {_t63(udp_resp):.3f} s, sim {_t63(sim_resp):.3f} s")
    assert sim.seen == udp.seen
    assert sim.results == udp.results
    assert abs(_t63(sim_resp) - _t63(udp_resp)) <= 0.15
    assert abs(_at(sim_resp, 2.5) - _at(udp_resp, 2.5)) <= 0.1
    assert udp_link[1].error is None


def test_deterministic_for_a_seed_and_faster_than_real_time() -> None:
    cfg = AutopilotConfig.model_validate({
        "faults": {"seed": 4, "both": {"loss_probability": 0.1, "delay_ms": 30.0,
                                       "jitter_ms": 20.0}},
        "dynamics": {"model": "autopilot", "wind": {"enabled": True}}})

    def run(seed: int) -> tuple[np.ndarray, list[str], float]:
        link = SimulatedVehicleLink(cfg, seed=seed)
        d = Driver(link, sim=True)
        cpu0 = time.process_time()
        fly(d, "px4")
        for _ in range(int(30.0 / TICK_S)):  # and 30 s of standing, streaming nothing
            d.tick()
        return link.truth().pos_ned_m, d.results, link.now_s / (time.process_time() - cpu0)

    a, ra, speed = run(1)
    b, rb, _ = run(1)
    c, _, _ = run(2)
    print(f"simulated link: {speed:.0f}x real time (CPU)")
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    assert not np.array_equal(a, c)  # other gusts, other faults
    assert speed >= 20.0


class _Clock:
    """A manual clock its owner moves (the companion's ManualClock has this shape)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


def test_on_an_injected_clock_the_owner_moves_time() -> None:
    clock = _Clock()
    link = SimulatedVehicleLink(AutopilotConfig(), clock=clock)
    link.advance(0.0)  # nothing moves until the owner moves the clock
    assert link.telemetry() is None and link.now_s == 1000.0
    for _ in range(20):  # the owner's loop: move the clock, then step the link by as much
        clock.advance(0.05)
        link.advance(0.05)
    tel = link.telemetry()
    assert tel is not None and tel.mode == "POSCTL"
    assert 1000.0 < tel.time_s <= clock.t and tel.position_age_s < 0.05  # 30 Hz stream
    assert link.arm().accepted  # a blocking form moves the (movable) clock itself
    assert clock.t > 1001.0 and link.now_s == clock.t
    assert link.truth().armed
