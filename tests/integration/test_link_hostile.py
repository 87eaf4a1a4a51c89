"""The link against a hostile network, over real UDP with the mock autopilot (issue 12).

One case per finding; each asserts the link stays alive (no exception on the loop's
send path, the autopilot still heard and still receiving setpoints) and that the reason
is counted in ``LinkStats``:

- many new UDP source ports (12.1): pymavlink's ``udpin`` raised ``RuntimeError: Set
  changed size during iteration`` from the send path and answered every sender; here
  every stranger's datagram is dropped unparsed (``foreign_address``) and receives
  nothing, signed or unsigned;
- a spoofed HEARTBEAT claiming another mode from a stranger (12.12) is not heard;
- NaN, inf or absurd values in LOCAL_POSITION_NED (12.4) never reach Telemetry
  (``telemetry_invalid``), both backends;
- a 0.8 s SIGSTOP of the companion process (12.10): ages are the autopilot's, the
  backlog is dropped (``telemetry_stale``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import free_udp_port
from link_peer import wait_until
from link_relay import CorruptingRelay
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_mav.io.mavlink import LinkSettings, VehicleLink, connect_link
from apf_mav.io.mavlink import protocol as p
from apf_mav.io.mavlink.state import MAX_ABS_POSITION_M, MAX_ABS_VELOCITY_M_S
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

KEY = bytes(range(32))


class Streamer:
    """The daemon's loop in miniature: a zero-velocity setpoint every 20 ms, recording
    any exception the send path raises instead of dying."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link
        self.errors: list[BaseException] = []
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="streamer", daemon=True)

    def __enter__(self) -> Streamer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            try:
                self.link.send_velocity(np.zeros(3))
                self.sent += 1
            except Exception as e:  # the finding: the loop's send raised
                self.errors.append(e)


@pytest.fixture(params=["unsigned", "signed"])
def rig(request: pytest.FixtureRequest, tmp_path: Path
        ) -> Iterator[tuple[VehicleLink, MockAutopilot]]:
    port = free_udp_port()
    extra: dict[str, object] = {}
    ap_cfg: dict[str, object] = {"links": [f"udpout://127.0.0.1:{port}"]}
    if request.param == "signed":
        key_file = tmp_path / "key"
        key_file.write_text(KEY.hex())
        key_file.chmod(0o600)
        extra["signing_key_file"] = key_file
        ap_cfg["signing"] = {"key_hex": KEY.hex()}
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}", **extra))  # type: ignore[arg-type]
    ap = MockAutopilot(AutopilotConfig.model_validate(ap_cfg)).start()
    try:
        yield link, ap
    finally:
        link.close()
        ap.stop()


def _packet(sysid: int, custom_mode: int) -> bytes:
    """A valid (unsigned) MAVLink 2 PX4 HEARTBEAT from ``sysid``/1."""
    class Sink:
        out = b""

        def write(self, b: bytes) -> None:
            Sink.out = bytes(b)

    mav = mavlink2.MAVLink(Sink(), srcSystem=sysid, srcComponent=1)
    mav.send(mav.heartbeat_encode(2, p.MAV_AUTOPILOT_PX4,
                                  p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 4))
    return Sink.out


def test_many_new_source_ports_neither_kill_nor_hear_the_link(
        rig: tuple[VehicleLink, MockAutopilot]) -> None:
    link, ap = rig
    assert link.wait_autopilot(15.0)
    mode = ap.truth().mode
    spoof = _packet(1, p.PX4_MODES["LAND"])  # claims to be the autopilot, in LAND
    senders = []
    try:
        with Streamer(link) as loop:
            for batch in range(8):  # 400 senders, 50 at a time (what the socket buffer holds)
                for i in range(50):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s.bind(("127.0.0.1", 0))
                    s.setblocking(False)
                    senders.append(s)
                    kind = i % 3
                    data = (b"\x00" if kind == 0 else spoof if kind == 1
                            else _packet(2 + (batch * 50 + i) % 250, p.PX4_MODES["OFFBOARD"]))
                    s.sendto(data, ("127.0.0.1", link.settings.connection.port))
                n = len(senders)
                assert wait_until(lambda n=n: link.stats.foreign_address >= n)
            accepted = ap.stats()["setpoints_accepted"]
            assert isinstance(accepted, int)
            # the loop keeps streaming to the autopilot after the flood
            assert wait_until(lambda: ap.stats()["setpoints_accepted"] >= accepted + 25)  # type: ignore[operator]
        assert loop.errors == []
        st = link.stats
        assert st.foreign_address == len(senders) == 400
        assert st.foreign == 0 and st.repins == 0 and st.parse_errors == 0
        for s in senders:  # no stranger received a single byte of ours
            with pytest.raises(BlockingIOError):
                s.recv(65535)
        tel = link.telemetry()
        assert tel is not None and tel.mode == mode == ap.truth().mode  # the spoof was not heard
        assert link.autopilot_alive()
    finally:
        for s in senders:
            s.close()


def test_a_spoofed_mode_heartbeat_from_a_stranger_is_not_heard(
        rig: tuple[VehicleLink, MockAutopilot]) -> None:
    """Issue 12.12 with the address pinned: one HEARTBEAT claiming OFFBOARD (PX4 POSCTL
    is the mock's start mode) from another address changes nothing, signing or not."""
    link, ap = rig
    assert link.wait_autopilot(15.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(_packet(1, p.PX4_MODES["OFFBOARD"]), ("127.0.0.1",
                                                       link.settings.connection.port))
        assert wait_until(lambda: link.stats.foreign_address == 1)
    t0 = time.monotonic()
    assert wait_until(lambda: (link.telemetry() is not None
                               and time.monotonic() - link.telemetry().heartbeat_age_s > t0))  # type: ignore[union-attr]
    tel = link.telemetry()
    assert tel is not None and tel.mode == ap.truth().mode == "POSCTL"


BAD_POSITIONS = {
    "nan_x": (math.nan, 0.0, 0.0, 0.0, 0.0, 0.0),
    "inf_vz": (0.0, 0.0, 0.0, 0.0, 0.0, math.inf),
    "absurd_y": (0.0, 1e30, 0.0, 0.0, 0.0, 0.0),
    "beyond_range_z": (0.0, 0.0, -2.0 * MAX_ABS_POSITION_M, 0.0, 0.0, 0.0),
    "beyond_speed_vx": (0.0, 0.0, 0.0, 2.0 * MAX_ABS_VELOCITY_M_S, 0.0, 0.0),
}


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
@pytest.mark.parametrize("bad", list(BAD_POSITIONS), ids=list(BAD_POSITIONS))
def test_bad_local_position_never_reaches_telemetry(backend: str, bad: str) -> None:
    port = free_udp_port()
    link = connect_link(LinkSettings(backend=backend, url=f"udpin://127.0.0.1:{port}"))
    try:
        with CorruptingRelay(port) as relay:
            ap = MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{relay.port}"]))
            with ap:
                assert link.wait_autopilot(15.0)
                good = link.telemetry()
                assert good is not None
                relay.position = BAD_POSITIONS[bad]
                seen = []

                def invalid_counted() -> bool:
                    tel = link.telemetry()
                    if tel is not None:
                        seen.append(tel)
                    return link.stats.telemetry_invalid >= 10

                assert wait_until(invalid_counted)
                for tel in seen:  # every Telemetry read during the fault is a good one
                    assert np.all(np.isfinite(tel.pos_ned_m))
                    assert np.all(np.abs(tel.pos_ned_m) <= MAX_ABS_POSITION_M)
                    assert np.all(np.abs(tel.vel_ned_m_s) <= MAX_ABS_VELOCITY_M_S)
                # the last good sample ages: the companion's stale-telemetry failsafe sees it
                assert wait_until(lambda: link.telemetry().position_age_s > 0.3)  # type: ignore[union-attr]
                assert relay.rewritten >= link.stats.telemetry_invalid
                relay.position = None
                assert wait_until(lambda: link.telemetry().position_age_s < 0.1)  # type: ignore[union-attr]
                assert link.autopilot_alive()
                assert link.arm().accepted
    finally:
        link.close()


def test_a_stalled_companion_sees_its_backlog_as_old() -> None:
    """The companion process is stopped for 0.8 s and resumed. Every Telemetry it reads
    is aged by the autopilot's clock: the sample time it reports is the mock's own
    stamp (time_boot_ms mapped to local time) within 50 ms, before and after the stall,
    so no buffered sample looks new; the samples older than telemetry_max_age_s when
    read back are dropped and counted."""
    port = free_udp_port()
    child = subprocess.Popen([sys.executable, str(Path(__file__).with_name(
        "link_stall_child.py")), str(port), "30"], stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: list[dict[str, float]] = []
    reader = threading.Thread(target=lambda: lines.extend(
        json.loads(line) for line in child.stdout or ()), daemon=True)  # type: ignore[misc]
    reader.start()
    try:
        with MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{port}"])) as ap:
            boot0 = time.monotonic() - ap.now_s()  # the mock's boot on our clock
            assert wait_until(lambda: sum("t" in ln for ln in lines) >= 20, 20.0)
            os.kill(child.pid, signal.SIGSTOP)
            t_stop = time.monotonic()
            threading.Event().wait(0.8)  # the fault itself: 0.8 s stopped
            t_cont = time.monotonic()
            os.kill(child.pid, signal.SIGCONT)
            assert wait_until(lambda: any(ln["now"] > t_cont and ln.get("age", 9.0) < 0.1
                                          for ln in lines), 10.0)
        after = [ln for ln in lines if ln["now"] > t_cont]
        assert after and all(ln["alive"] for ln in after[:10])
        for ln in lines:
            if "t" in ln:
                assert ln["t"] == pytest.approx(ln["boot"] + boot0, abs=0.05), ln
                # age = (time of the telemetry() call) - t; "now" is read just after it
                assert 0.0 <= (ln["now"] - ln["t"]) - ln["age"] < 0.01, ln
        # the first read after the resume: either the pre-stall sample, 0.8 s old, or a
        # sample from the end of the stall; never an old sample that looks new
        first = after[0]
        assert first["age"] >= 0.7 or first["t"] >= t_cont - 0.3 - 0.05, first
        # the samples of the first ~0.5 s of the stall were too old to use: counted
        assert after[-1]["stale"] >= 5
        assert t_cont - t_stop >= 0.8
    finally:
        child.terminate()
        child.wait(timeout=10)
        reader.join(timeout=5)
        if child.stdout is not None:
            child.stdout.close()
    assert child.returncode in (0, -signal.SIGTERM)
