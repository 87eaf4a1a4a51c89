"""Mock-autopilot links: several clients at once over udpout/udpin/tcpin, replies to the
sender only, link fault injection (loss, delay, duplication), and a bounded clean stop.

Measured: with 150 ms injected each way a COMMAND_LONG -> COMMAND_ACK round trip takes
>= 300 ms; with duplication probability 1 every HEARTBEAT sequence number arrives twice.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest
from autopilot_client import CLIENT_COMPID, CLIENT_SYSID, ApClient
from conftest import free_port, free_udp_port
from pymavlink import mavutil

from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = pytest.mark.integration


def _hb_config(links: list[str], **over: Any) -> AutopilotConfig:
    return AutopilotConfig.model_validate({"links": links,
                                           "stream_rates_hz": {"HEARTBEAT": 10.0}, **over})


@pytest.fixture
def multi() -> Iterator[tuple[MockAutopilot, int, int, int, int]]:
    a, b, tcp = free_udp_port(), free_udp_port(), free_port()
    links = [f"udpout://127.0.0.1:{a}", f"udpout://127.0.0.1:{b}", "udpin://127.0.0.1:0",
             f"tcpin://127.0.0.1:{tcp}"]
    ap = MockAutopilot(_hb_config(links)).start()
    try:
        yield ap, a, b, ap.port("udpin://127.0.0.1:0"), tcp
    finally:
        ap.stop()


def test_two_udp_clients_see_telemetry_and_acks_go_to_the_sender(
        multi: tuple[MockAutopilot, int, int, int, int]) -> None:
    ap, a, b, _, _ = multi
    companion, gcs = ApClient(a), ApClient(b)
    try:
        assert companion.arm() == 0
        gcs.wait("HEARTBEAT", lambda m: m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED)
        gcs.drain()
        assert "COMMAND_ACK" not in gcs.latest  # the ACK went to the companion only
        assert gcs.command(400, 0.0) == 0  # the ground station disarms
        companion.wait("HEARTBEAT",
                       lambda m: not m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED)
        ack = gcs.latest["COMMAND_ACK"]
        assert (ack.target_system, ack.target_component) == (CLIENT_SYSID, CLIENT_COMPID)
    finally:
        companion.close()
        gcs.close()
    assert not ap.truth().armed


def test_udpin_and_tcpin_clients(multi: tuple[MockAutopilot, int, int, int, int]) -> None:
    _, _, _, udpin_port, tcp_port = multi
    u = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udpin_port}", source_system=246)
    t = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp_port}", source_system=247)
    try:
        for conn in (u, t):
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # a GCS heartbeat makes us known (UDP)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
            assert hb is not None and hb.autopilot == modes.MAV_AUTOPILOT_PX4
            conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
            pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5.0)
            assert pv is not None and pv.param_id == "COM_OF_LOSS_T"
            assert pv.param_value == pytest.approx(1.0)
    finally:
        u.close()
        t.close()


def test_request_message_and_param_list(multi: tuple[MockAutopilot, int, int, int, int]) -> None:
    ap, a, _, _, _ = multi
    c = ApClient(a)
    try:
        assert c.command(512, 148.0) == 0  # AUTOPILOT_VERSION
        v = c.wait("AUTOPILOT_VERSION")
        m = mavutil.mavlink
        for cap in (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2, m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                    m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                    m.MAV_PROTOCOL_CAPABILITY_MISSION_INT, m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
            assert v.capabilities & cap
        assert v.uid != 0
        assert c.command(512, 242.0) == 0
        home = c.wait("HOME_POSITION")
        assert home.latitude == round(ap.config.home.lat_deg * 1e7)
        assert c.command(512, 9999.0) == 2  # DENIED: no such message
        assert c.command(31000) == 3  # UNSUPPORTED command
        c.send("param_request_list_send", 1, 1)
        names = {c.wait("PARAM_VALUE").param_id for _ in range(len(ap.params))}
        assert names == set(ap.params.names())
        refused = c.set_param("COM_OF_LOSS_T", 99.0)  # out of range: value unchanged
        assert refused.param_value == pytest.approx(1.0)
        assert any("COM_OF_LOSS_T" in text for text in c.statustexts)  # sent before it
    finally:
        c.close()


def test_inbound_loss_drops_commands_but_telemetry_flows() -> None:
    port = free_udp_port()
    cfg = _hb_config([f"udpout://127.0.0.1:{port}"],
                     faults={"inbound": {"loss_probability": 1.0}})
    with MockAutopilot(cfg) as ap:
        c = ApClient(port)
        try:
            with pytest.raises(AssertionError, match="COMMAND_ACK"):
                c.command(400, 1.0, timeout=1.0)
            c.wait("LOCAL_POSITION_NED")
        finally:
            c.close()
        assert not ap.truth().armed
        assert ap.fault_counters()["inbound"]["dropped"] >= 1


def test_delay_and_duplication_are_measured_on_the_wire() -> None:
    port = free_udp_port()
    cfg = _hb_config([f"udpout://127.0.0.1:{port}"],
                     faults={"seed": 3,
                             "both": {"delay_ms": 150.0, "duplicate_probability": 1.0}})
    with MockAutopilot(cfg):
        c = ApClient(port)
        try:
            t0 = time.monotonic()
            assert c.arm() == 0
            rtt = time.monotonic() - t0
            assert rtt >= 0.3, f"round trip {rtt:.3f} s with 150 ms each way"
            seqs = [c.wait("HEARTBEAT").get_seq() for _ in range(8)]
        finally:
            c.close()
    assert all(seqs.count(s) == 2 for s in set(seqs[1:-1]))


def test_stop_is_bounded_and_frees_the_ports() -> None:
    tcp = free_port()
    ap = MockAutopilot(_hb_config(["udpin://127.0.0.1:0", f"tcpin://127.0.0.1:{tcp}"])).start()
    udp_port = ap.port("udpin://127.0.0.1:0")
    t0 = time.monotonic()
    ap.stop()
    assert time.monotonic() - t0 < 2.5
    ap.stop()  # idempotent
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", udp_port))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", tcp))


def test_signed_link_obeys_signed_clients_only() -> None:
    key = bytes(range(32))
    a, b = free_udp_port(), free_udp_port()
    cfg = _hb_config([f"udpout://127.0.0.1:{a}", f"udpout://127.0.0.1:{b}"],
                     signing={"key_hex": key.hex(), "link_id": 3})
    with MockAutopilot(cfg) as ap:
        signed, unsigned = ApClient(a), ApClient(b)
        try:
            signed.conn.setup_signing(key, sign_outgoing=True, link_id=7)
            signed.wait("HEARTBEAT")
            assert signed.conn.mav.signing.goodsig_count > 0  # the autopilot signs
            unsigned.send("heartbeat_send", 6, 8, 0, 0, 0)  # allowed unsigned
            with pytest.raises(AssertionError, match="COMMAND_ACK"):
                unsigned.command(400, 1.0, timeout=1.0)  # refused: not signed
            assert not ap.truth().armed
            assert signed.arm() == 0
            counters = ap.signing_counters()
        finally:
            signed.close()
            unsigned.close()
    assert ap.truth().armed
    assert counters["rejected"] >= 1 and counters["unsigned_accepted"] >= 1
    assert counters["good"] >= 1


def test_tcpout_link_connects_to_a_listening_client() -> None:
    port = free_port()
    server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=248)
    try:
        with MockAutopilot(_hb_config([f"tcpout://127.0.0.1:{port}"])):
            hb = server.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
            assert hb is not None and hb.get_srcSystem() == 1
            server.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = server.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
            assert ack is not None and ack.result == 0
    finally:
        server.close()
