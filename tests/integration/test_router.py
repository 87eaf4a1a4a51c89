"""``apf-mav router``: clients that share only the router exchange data, and the shipped
deployment example (mutual TLS, user-password, access control) really routes, authenticates
and filters: real Zenoh sessions on 127.0.0.1, ports free at run time, scouting off."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
import tomli_w
import zenoh
from conftest import free_port

from apf_mav.companion.config import config_from_dict
from apf_mav.io.zenoh_io import ZenohSettings, open_session
from apf_mav.ops.router import router_config_from_dict, run_router
from apf_mav.paths import shipped_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def _open_when_up(settings: ZenohSettings, timeout_s: float = 20.0) -> zenoh.Session:
    """A client session, retried until the router accepts it (a client's open fails at
    once while nothing listens)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(settings)
        except ConnectionError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _exchange(pub: zenoh.Session, sub_session: zenoh.Session, key: str,
              timeout_s: float = 10.0) -> list[bytes]:
    """Put ``<key> = n`` from ``pub`` until ``sub_session`` receives one; every payload
    the subscriber got (empty if none within ``timeout_s``)."""
    sub = sub_session.declare_subscriber(key, zenoh.handlers.FifoChannel(256))
    got: list[bytes] = []
    try:
        deadline = time.monotonic() + timeout_s
        n = 0
        while time.monotonic() < deadline and not got:
            n += 1
            pub.put(key, str(n).encode())
            while (s := sub.try_recv()) is not None:
                got.append(s.payload.to_bytes())
            time.sleep(0.02)
        return got
    finally:
        sub.undeclare()


@pytest.fixture
def router_process(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = {"router": {"name": "test-router"},
           "zenoh": {"listen": [endpoint], "multicast_scouting": False}}
    path = tmp_path / "router.toml"
    path.write_text(tomli_w.dumps(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "apf_mav", "router", "--config", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield proc, endpoint
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()


def test_two_clients_that_share_only_the_router_exchange_data(
        router_process: tuple[subprocess.Popen[str], str]) -> None:
    proc, endpoint = router_process
    client = ZenohSettings(mode="client", connect=[endpoint], multicast_scouting=False)
    with ExitStack() as stack:
        a = stack.enter_context(_open_when_up(client))
        b = stack.enter_context(_open_when_up(client))
        # neither listens: each is connected to the router only
        assert list(a.info.routers_zid()) == list(b.info.routers_zid())
        assert len(list(a.info.routers_zid())) == 1 and not list(a.info.peers_zid())
        assert _exchange(a, b, "apf/fleet/uav1/state")
        assert _exchange(b, a, "apf/fleet/uav2/state")
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, out
    assert "test-router" in out and "listening on" in out


def test_router_config_errors_are_named(tmp_path: Path) -> None:
    path = tmp_path / "router.toml"
    path.write_text('[router]\nname = "r"\n[zenoh]\nmode = "peer"\nlisten = []\nbogus = 1\n')
    res = subprocess.run([sys.executable, "-m", "apf_mav", "router", "--config", str(path)],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 2
    assert "zenoh.bogus: unknown key" in res.stderr
    assert "Traceback" not in res.stderr


# ----------------------------------------------------------- the TLS deployment example
def _client(pki: dict[str, Path], endpoint: str, user: str, password: str,
            monkeypatch: pytest.MonkeyPatch, retry: bool = True) -> zenoh.Session:
    """A session opened from the shipped px4-serial-tls.toml, as the companion reads it
    (its password from $APF_MAV_ZENOH_PASSWORD), with the test's certificates, router
    endpoint and user."""
    data: dict[str, Any] = tomllib.loads(shipped_config("px4-serial-tls").read_text())
    z = data["zenoh"]
    z["connect"] = [endpoint]
    z["tls"].update(root_ca_certificate=str(pki["ca"]), connect_certificate=str(pki[user]),
                    connect_private_key=str(pki[f"{user}-key"]))
    z["auth"]["user"] = user
    cfg = config_from_dict(data)
    monkeypatch.setenv("APF_MAV_ZENOH_PASSWORD", password)
    return _open_when_up(cfg.zenoh) if retry else open_session(cfg.zenoh)


def test_tls_user_password_and_acl_router_from_the_deployment_example(
        pki: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    endpoint = f"tls/localhost:{free_port()}"
    data: dict[str, Any] = tomllib.loads(
        shipped_config("px4-serial-tls-router").read_text())
    data["zenoh"]["listen"] = [endpoint]
    data["zenoh"]["tls"].update(root_ca_certificate=str(pki["ca"]),
                                listen_certificate=str(pki["router"]),
                                listen_private_key=str(pki["router-key"]))
    data["zenoh"]["auth"]["dictionary_file"] = str(pki["users"])
    cfg = router_config_from_dict(data)
    stop, ready = threading.Event(), threading.Event()
    thread = threading.Thread(target=run_router, args=(cfg, stop, ready.set), daemon=True)
    thread.start()
    try:
        assert ready.wait(20), "the router did not come up"
        with ExitStack() as stack:
            uav1 = stack.enter_context(_client(pki, endpoint, "uav1", "pw-uav1",
                                               monkeypatch))
            uav2 = stack.enter_context(_client(pki, endpoint, "uav2", "pw-uav2",
                                               monkeypatch))
            perception = stack.enter_context(_client(pki, endpoint, "perception",
                                                     "pw-perception", monkeypatch))
            # allowed: perception puts uav1's goal, uav1 receives it over mutual TLS
            assert _exchange(perception, uav1, "apf/uav1/goal")
            # allowed: vehicles see each other's fleet state
            assert _exchange(uav1, uav2, "apf/fleet/uav1/state")
            # denied: a vehicle may not put goals. uav1 puts "bad" on uav2's goal before
            # every legitimate put from perception; once uav2 has received perception's,
            # none of uav1's (sent earlier each round) came through
            sub = uav2.declare_subscriber("apf/uav2/goal", zenoh.handlers.FifoChannel(256))
            got: list[bytes] = []
            deadline = time.monotonic() + 10
            n = 0
            while time.monotonic() < deadline and sum(p.startswith(b"ok") for p in got) < 5:
                n += 1
                uav1.put("apf/uav2/goal", f"bad{n}".encode())
                perception.put("apf/uav2/goal", f"ok{n}".encode())
                while (s := sub.try_recv()) is not None:
                    got.append(s.payload.to_bytes())
                time.sleep(0.02)
            sub.undeclare()
            assert sum(p.startswith(b"ok") for p in got) >= 5, got
            assert not [p for p in got if p.startswith(b"bad")], got
        # a wrong password is refused at the handshake
        with pytest.raises(ConnectionError):
            _client(pki, endpoint, "uav1", "wrong", monkeypatch, retry=False).close()
    finally:
        stop.set()
        thread.join(10)
    assert not thread.is_alive()
