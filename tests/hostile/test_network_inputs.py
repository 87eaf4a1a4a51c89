"""Issue 12's hostile network inputs against one real daemon (``tests/hostile/harness.py``):
each case attacks while the vehicle hovers ENGAGED at its goal, then checks over a window
of at least 2 s of the daemon's ticks that it is alive, still ENGAGED, the setpoints reach
the autopilot at >= 45 Hz with no gap over 100 ms, and the reason is counted in the status.

The cases share the daemon (none of them may disengage it) and run in file order. The
flood (item 7) is tests/hostile/test_flood.py (the "lean" helper's); the config corpus
(item 5) is test_config_corpus.py; the process faults (the SIGSTOP stall, a wall-clock
step) need a daemon each: test_process_faults.py.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from harness import GOAL_NED, Rig, heartbeat, local_position, rig, udp_sockets

from apf_mav.io.encode import encode_track
from apf_mav.io.mavlink.protocol import PX4_MODES
from apf_mav.io.zenoh_io import TrackPublisher, key_obstacle

# one daemon for the module (its last test checks it survived them all): one worker
pytestmark = [pytest.mark.hostile, pytest.mark.e2e, pytest.mark.solo,
              pytest.mark.xdist_group("hostile_network_inputs"), pytest.mark.timeout(600)]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    with rig(tmp_path_factory.mktemp("daemon")) as r:
        yield r


def obstacle(track_id: str, position: list[float], **kw: Any) -> bytes:
    return encode_track(track_id, "obstacle", position, stamp=kw.pop("stamp", time.time()),
                        **kw)


def raw_track(track_id: str, position: list[Any], **fields: Any) -> bytes:
    """A track message the encoder would refuse (out-of-range numbers), as JSON text."""
    return json.dumps({"schema": "apf-mav/track/1", "id": track_id, "role": "obstacle",
                       "stamp": time.time(), "position": position, **fields}).encode()


# 1 ---------------------------------------------------------------------------------
def test_01_datagrams_from_many_udp_source_ports(daemon: Rig) -> None:
    """100 new source ports each send valid heartbeats of the autopilot's ids: dropped
    unparsed (``link.foreign_address``), and none of them receives a single setpoint."""
    socks = udp_sockets(100)
    try:
        before = daemon.counter("link", "foreign_address")
        with daemon.window() as w:
            for k in range(1, 4):
                for s in socks:
                    s.sendto(heartbeat(PX4_MODES["OFFBOARD"]), ("127.0.0.1",
                                                                daemon.companion_port))
                # a round at a time: 300 at once can overflow the socket's receive buffer
                # while the daemon is descheduled, and the kernel's drops count nowhere
                daemon.wait_counter("link", "foreign_address", before + 100 * k)
        daemon.assert_healthy(w)
        for s in socks:
            with pytest.raises(BlockingIOError):
                s.recv(4096)
    finally:
        for s in socks:
            s.close()


# 2 ---------------------------------------------------------------------------------
def test_02_coordinates_beyond_physical_ranges(daemon: Rig) -> None:
    """A position of 1e308 and polygon vertices at 1e200: refused by the codec, counted."""
    before = daemon.counter("rejected", "codec")
    square = [[1e200, 1e200], [-1e200, 1e200], [-1e200, -1e200], [1e200, -1e200]]
    with daemon.window() as w:
        for i in range(10):
            daemon.session.put(key_obstacle("apf", "huge"), raw_track(f"h{i}", [1e308, 0, 0]))
            daemon.session.put(key_obstacle("apf", "poly"), raw_track(
                f"p{i}", [1.0, 0.0, 0.0], shape={"type": "polygon", "vertices": square}))
        daemon.wait_counter("rejected", "codec", before + 20)
    daemon.assert_healthy(w)
    assert daemon.status()["tracks"]["obstacles"] == 0


# 3 ---------------------------------------------------------------------------------
def test_03_a_deeply_nested_command(daemon: Rig) -> None:
    """5000 nested brackets on the command key, from the operator (whose commands do
    arrive): refused before any parsing, counted as ``rejected.command``."""
    before = daemon.counter("rejected", "command")
    with daemon.window() as w:
        daemon.command_as_operator(b"[" * 5000)
        daemon.command_as_operator(b'{"command": ' * 3000 + b'"land"' + b"}" * 3000)
        daemon.wait_counter("rejected", "command", before + 2)
    daemon.assert_healthy(w)


# 4 ---------------------------------------------------------------------------------
def test_04_nan_telemetry_from_the_autopilots_own_address(daemon: Rig) -> None:
    """LOCAL_POSITION_NED with NaN, injected from the autopilot's address (an on-path
    attacker): dropped where it enters (``link.telemetry_invalid``)."""
    before = daemon.counter("link", "telemetry_invalid")
    boot_ms = int(daemon.ap.now_s() * 1000)
    with daemon.window() as w:
        for k in range(5):
            daemon.tap.inject(local_position(boot_ms + k, math.nan, 0.0, -2.0, 0.0, 0.0, 0.0))
            daemon.tap.inject(local_position(boot_ms + k, 0.0, 0.0, -2.0, math.inf, 0.0, 0.0))
        daemon.wait_counter("link", "telemetry_invalid", before + 10)
    daemon.assert_healthy(w)
    assert daemon.status()["position_ned_m"] is not None


# 6 ---------------------------------------------------------------------------------
def test_06_a_full_table_keeps_the_obstacle_that_matters(daemon: Rig) -> None:
    """1,200 fake obstacle ids kept alive far away fill the 1,000-track table; a real
    obstacle 2 m from the vehicle still gets in (the farthest are evicted) and the
    planner's clearance shows it."""
    fakes = [[obstacle(f"fake{k}-{i}", [500.0 + i, 300.0 + k, -2.0])
              for i in range(200)] for k in range(6)]
    batches = [json.dumps({"tracks": [json.loads(t) for t in b]}).encode() for b in fakes]
    pos = daemon.status()["position_ned_m"]
    real_at = [pos[0] + 2.0, pos[1], pos[2]]
    with TrackPublisher(daemon.session, key_obstacle("apf", "real")) as real:
        with daemon.window() as w:
            deadline = time.monotonic() + 60.0
            seen: dict[str, Any] | None = None
            n = 0
            while seen is None and time.monotonic() < deadline:
                # the real obstacle at 20 Hz; one batch of fakes every other put, so each
                # is refreshed every 0.6 s, well within delete_after_s
                real.put(obstacle("real", real_at, velocity=[0.0, 0.0, 0.0],
                                  shape={"type": "sphere", "radius": 0.5}))
                if n % 2 == 0:
                    k = (n // 2) % len(batches)
                    daemon.session.put(key_obstacle("apf", f"fakes{k}"), batches[k])
                n += 1
                time.sleep(0.05)  # the publishers' pace, not a synchronisation
                st = daemon.status()
                if st["estimation"].get("evicted", 0) > 0 and \
                        (st["min_clearance_m"] or 99.0) < 2.0:
                    seen = st
            assert seen is not None, daemon.status()
        print(f"table full: {seen['tracks']['obstacles']} obstacles, "
              f"{seen['estimation']['evicted']} evicted, clearance {seen['min_clearance_m']}")
        assert seen["tracks"]["obstacles"] >= 990
    daemon.assert_healthy(w)
    daemon.wait_status(lambda s: s["tracks"]["obstacles"] == 0, 30.0, "the fakes expired")


# 7: the flood of valid tracks: tests/hostile/test_flood.py (the "lean" helper) ---------


# 8 ---------------------------------------------------------------------------------
def test_08_twenty_ten_megabyte_samples(daemon: Rig) -> None:
    """Dropped by Zenoh (``max_message_size``) before they reach Python: the daemon's RSS
    barely moves and the codec never sees them; a normal track after them gets in."""
    big = b"x" * (10 * 1024 * 1024)
    rss0, codec0 = daemon.rss_mb(), daemon.counter("rejected", "codec")
    with daemon.window() as w:
        for _ in range(20):
            daemon.session.put(key_obstacle("apf", "big"), big)
        # then a normal track on the same session, published as a perception source does
        # (every 0.5 s until it is seen): Zenoh may close the link an oversized message
        # came on, and what is put before the session has reconnected is lost
        deadline = time.monotonic() + 60.0
        while True:
            daemon.session.put(key_obstacle("apf", "after"),
                               obstacle("after", [40.0, 40.0, -2.0]))
            try:
                daemon.wait_status(lambda s: s["tracks"]["obstacles"] >= 1, 0.5,
                                   "the track after")
                break
            except AssertionError:
                if time.monotonic() > deadline:
                    raise
    growth = daemon.rss_mb() - rss0
    print(f"twenty 10 MB samples: RSS {rss0:.1f} MB -> +{growth:.1f} MB")
    daemon.assert_healthy(w)
    assert growth < 10.0
    assert daemon.counter("rejected", "codec") == codec0


# 9 ---------------------------------------------------------------------------------
def test_09_stamps_lagging_three_to_five_seconds(daemon: Rig) -> None:
    """Older than the table keeps a track (``delete_after_s``): refused at decode with
    its reason and counted, never accepted-then-deleted unseen."""
    before = daemon.counter("rejected", "codec")
    superseded = daemon.counter("intake", "superseded")
    with daemon.window() as w:
        for k in range(10):
            daemon.session.put(key_obstacle("apf", "laggy"), obstacle(
                "laggy", [6.0, 0.0, -2.0], stamp=time.time() - 3.0 - 0.2 * k))
        # each one counted: refused at decode, or superseded by a newer sample of the same
        # track before a tick took it (the inbox keeps a track's newest, issue 12 item 7)
        s = daemon.wait_status(lambda s: s["rejected"]["codec"] + s["intake"]["superseded"]
                               >= before + superseded + 10, 20.0, "the ten samples counted")
        assert s["rejected"]["codec"] > before
    daemon.assert_healthy(w)


# 11 --------------------------------------------------------------------------------
def test_11a_commands_from_a_peer_nobody_named(daemon: Rig) -> None:
    """land / disengage / hold from the network's session: Zenoh's access control drops
    them before the daemon (the status names who may command); the vehicle flies on."""
    with daemon.window() as w:
        for word in (b"land", b"disengage", b"hold", b'{"command": "land"}') * 5:
            daemon.session.put("apf/uav1/command", word)
        # the operator's own malformed word, sent after them, arrives: they went first
        before = daemon.counter("rejected", "command")
        daemon.command_as_operator(b"bogus")
        daemon.wait_counter("rejected", "command", before + 1)
    daemon.assert_healthy(w)
    commands = daemon.status()["commands"]
    assert commands["accepted"] is True and "usernames operator" in commands["detail"]
    assert daemon.ap.truth().mode == "OFFBOARD"


def test_11b_a_goal_under_a_new_id_one_kilometre_away(daemon: Rig) -> None:
    before = daemon.counter("rejected", "goal")
    with daemon.window() as w:
        for _ in range(20):
            daemon.session.put("apf/uav1/goal", encode_track(
                "evil", "goal", [GOAL_NED[0] + 1000.0, 0.0, -2.0], stamp=time.time()))
            # and the same id jumping 1 km
            daemon.session.put("apf/uav1/goal", encode_track(
                "goal", "goal", [GOAL_NED[0], 1000.0, -2.0], stamp=time.time()))
        daemon.wait_counter("rejected", "goal", before + 40)
    daemon.assert_healthy(w)
    assert all(s["tracks"]["goal"] == 1 and s["distance_to_goal_m"] < 2.0
               for s in w.statuses), [(s["tracks"], s["distance_to_goal_m"]) for s in w.statuses]


# 12 --------------------------------------------------------------------------------
def test_12_a_spoofed_heartbeat_claiming_posctl(daemon: Rig) -> None:
    """From another address: dropped unparsed (``link.foreign_address``); the vehicle
    stays ENGAGED. (From the autopilot's own address it would preempt: signing closes
    that, docs/companion.md.)"""
    before = daemon.counter("link", "foreign_address")
    (spoofer,) = udp_sockets(1)
    try:
        with daemon.window() as w:
            for _ in range(10):
                spoofer.sendto(heartbeat(PX4_MODES["POSCTL"]),
                               ("127.0.0.1", daemon.companion_port))
            daemon.wait_counter("link", "foreign_address", before + 10)
        daemon.assert_healthy(w)
        assert daemon.status()["mode"] == "OFFBOARD"
    finally:
        spoofer.close()


def test_zz_the_daemon_survived_every_case(daemon: Rig, tmp_path: Path) -> None:
    with daemon.window() as w:
        pass
    daemon.assert_healthy(w)
    assert "Traceback" not in daemon.log_path.read_text()
