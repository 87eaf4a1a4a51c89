"""The autopilot clock mapping and the telemetry entry checks, on hand-made samples.

Every expected value is derived by hand from the rule in ``apf_mav.io.mavlink.clock``:
offset = the lowest ``recv - boot`` seen, creeping up by at most ``drift_rate`` per
second of receive time; local time of a sample = boot + offset.
"""

from __future__ import annotations

import math

import pytest

from apf_mav.io.mavlink import LinkSettings, LinkStats
from apf_mav.io.mavlink.clock import AutopilotClock, ClockVerdict
from apf_mav.io.mavlink.state import AutopilotView

pytestmark = pytest.mark.unit


def test_offset_is_the_lowest_delay_and_a_backlog_does_not_move_it() -> None:
    c = AutopilotClock(drift_rate=1e-3)
    # boot 10.000 s received at local 110.005 s: offset 100.005
    assert c.observe(10.000, 110.005).local_time_s == pytest.approx(110.005)
    # a faster sample: offset drops to 100.002 at once
    assert c.observe(10.033, 110.035).local_time_s == pytest.approx(10.033 + 100.002)
    # the stall: the next samples (taken at boot 10.066 .. 10.866) all arrive at 110.900
    for k in range(1, 26):
        boot = 10.033 + 0.033 * k
        m = c.observe(boot, 110.900)
        assert m.verdict == ClockVerdict.OK
        # offset may creep by 1e-3 * (110.900 - 110.035) = 0.865 ms at most, and only on
        # the first sample of the burst (the others arrive at the same instant)
        assert m.local_time_s == pytest.approx(boot + 100.002 + 0.000865, abs=1e-9)
        age = 110.900 - m.local_time_s
        assert age == pytest.approx(110.900 - boot - 100.002865, abs=1e-9)
    # the first sample of the burst was 0.831 s old on arrival (a receipt clock: 0 s)
    assert 110.900 - (10.066 + 100.002865) == pytest.approx(0.831135)


def test_the_offset_creeps_up_with_a_clock_that_runs_slower() -> None:
    """Our clock 100 ppm faster than the autopilot's: d grows 1e-4 s per s; the estimate
    follows at <= 1e-3 s/s, so it keeps up (ages stay at the true ~0)."""
    c = AutopilotClock(drift_rate=1e-3)
    for k in range(0, 601):  # 10 minutes at 1 Hz
        boot = float(k)
        recv = 500.0 + boot * (1 + 1e-4)
        m = c.observe(boot, recv)
        assert recv - m.local_time_s == pytest.approx(0.0, abs=1e-9)


def test_a_reboot_restarts_and_a_small_step_back_is_refused() -> None:
    c = AutopilotClock(reboot_backstep_s=1.0)
    c.observe(100.0, 200.0)
    c.observe(100.5, 200.5)
    # 0.2 s back: a late duplicate/reordered sample, refused
    assert c.observe(100.3, 200.6).verdict == ClockVerdict.OUT_OF_ORDER
    assert c.observe(100.5, 200.6).verdict == ClockVerdict.OUT_OF_ORDER  # the same stamp
    # 99.5 s back: the autopilot rebooted; the estimate restarts from this sample
    m = c.observe(1.0, 201.0)
    assert m.verdict == ClockVerdict.REBOOT and m.local_time_s == pytest.approx(201.0)
    assert c.observe(1.5, 201.5).local_time_s == pytest.approx(201.5)


def test_one_forged_future_stamp_costs_one_sample() -> None:
    c = AutopilotClock()
    c.observe(10.0, 110.0)
    c.observe(1000.0, 110.1)  # a stamp 990 s ahead pulls the offset down (to -889.9)
    m = c.observe(10.2, 110.2)  # the next genuine one is a huge step back: restart
    assert m.verdict == ClockVerdict.REBOOT and m.local_time_s == pytest.approx(110.2)


def _view(**kw: object) -> tuple[AutopilotView, LinkStats]:
    stats = LinkStats()
    view = AutopilotView(LinkSettings(**kw), stats)  # type: ignore[arg-type]
    assert view.on_heartbeat(393216, 129, 12, 2, 0.0)  # PX4 quad, armed, OFFBOARD
    return view, stats


@pytest.mark.parametrize(("pos", "vel"), [
    ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, -math.inf, 0.0)),
    ((0.0, 1e30, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 100_000.001), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (150.001, 0.0, 0.0)),
    ((None, 0.0, 0.0), (0.0, 0.0, 0.0)),  # MAVSDK's JSON writes NaN as null
    (("1", 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((True, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.0), (0.0, 0.0, 0.0)),
])
def test_invalid_positions_are_dropped_and_counted(pos: tuple[object, ...],
                                                    vel: tuple[object, ...]) -> None:
    view, stats = _view()
    assert not view.on_local_position(1000, pos, vel, 1.0)
    assert stats.telemetry_invalid == 1 and view.telemetry() is None
    assert view.on_local_position(1000, (1.0, 2.0, -3.0), (0.5, 0.0, 0.0), 1.0)
    tel = view.telemetry()
    assert tel is not None and tel.pos_ned_m.tolist() == [1.0, 2.0, -3.0]
    assert stats.telemetry_invalid == 1


def test_edges_of_the_ranges_are_accepted() -> None:
    view, stats = _view()
    assert view.on_local_position(0, (1e5, -1e5, 1e5), (150.0, -150.0, 0.0), 1.0)
    assert view.on_local_position(0xFFFFFFFF - 0, (0.0,) * 3, (0.0,) * 3, 1.0) is True
    assert stats.telemetry_invalid == 0
    assert not view.on_local_position(2**32, (0.0,) * 3, (0.0,) * 3, 1.0)  # not a uint32
    assert stats.telemetry_invalid == 1


def test_stale_samples_are_dropped_by_the_autopilot_clock() -> None:
    """max age 0.3 s: seeded at boot 1.000 -> 11.000 (offset 10); a sample stamped
    boot 1.100 arriving at 11.500: offset creeps by 1e-3 * 0.5 s to 10.0005, so it is
    0.3995 s old: dropped; boot 1.300 at 11.500 (no creep, same instant) is 0.1995 s
    old: taken, and Telemetry.time_s is 11.3005 (not the receipt time 11.5)."""
    view, stats = _view(telemetry_max_age_s=0.3)
    assert view.on_local_position(1000, (0.0,) * 3, (0.0,) * 3, 11.000)
    assert not view.on_local_position(1100, (1.0, 0.0, 0.0), (0.0,) * 3, 11.500)
    assert stats.telemetry_stale == 1
    assert view.on_local_position(1300, (3.0, 0.0, 0.0), (0.0,) * 3, 11.500)
    tel = view.telemetry()
    assert tel is not None and tel.time_s == pytest.approx(11.3005, abs=1e-12)
    assert tel.autopilot_time_s == pytest.approx(1.3) and tel.pos_ned_m[0] == 3.0
    assert not view.on_local_position(1300, (4.0, 0.0, 0.0), (0.0,) * 3, 11.510)
    assert stats.telemetry_out_of_order == 1
    assert view.on_local_position(5, (5.0, 0.0, 0.0), (0.0,) * 3, 12.0)  # rebooted
    assert stats.autopilot_reboots == 1


@pytest.mark.parametrize(("landed", "expected"), [(0, None), (1, True), (2, False),
                                                  (3, False), (4, False)])
def test_landed_states(landed: int, expected: bool | None) -> None:
    view, _stats = _view()
    assert view.on_landed(landed)
    assert view.on_local_position(0, (0.0,) * 3, (0.0,) * 3, 0.0)
    tel = view.telemetry()
    assert tel is not None and tel.landed is expected


@pytest.mark.parametrize("bad", [5, 255, -1, None, 1.5])
def test_unknown_landed_state_is_counted(bad: object) -> None:
    view, stats = _view()
    assert not view.on_landed(bad)
    assert stats.telemetry_invalid == 1


@pytest.mark.parametrize(("alt", "ok"), [(488.0, True), (-1000.0, True), (20_000.0, True),
                                         (-1000.5, False), (1e9, False),
                                         (math.nan, False), (None, False)])
def test_home_altitude_range(alt: object, ok: bool) -> None:
    view, stats = _view()
    assert view.on_home(alt) is ok
    assert view.home_alt_amsl_m() == (alt if ok else None)
    assert stats.telemetry_invalid == (0 if ok else 1)


@pytest.mark.parametrize("fields", [(None, 0, 12, 2), (2**32, 0, 12, 2), (0, 256, 12, 2),
                                    (0, 0, "12", 2), (0, 0, 12, -1)])
def test_bad_heartbeat_fields_are_counted(fields: tuple[object, ...]) -> None:
    stats = LinkStats()
    view = AutopilotView(LinkSettings(), stats)
    assert not view.on_heartbeat(*fields, 0.0)
    assert stats.telemetry_invalid == 1 and view.dialect_vehicle() is None


def test_link_stats_snapshot_is_a_copy_with_every_counter() -> None:
    s = LinkStats(sent=3)
    snap = s.snapshot()
    s.sent += 1
    assert snap.sent == 3 and s.sent == 4
    assert set(snap.as_dict()) >= {"foreign_address", "telemetry_invalid", "telemetry_stale",
                                   "repins", "unsent_no_peer", "parse_errors"}
