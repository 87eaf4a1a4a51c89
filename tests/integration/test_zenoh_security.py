"""Real TLS, mutual-TLS and user-password Zenoh sessions with certificates made at test time
(issue 12 item 11): who can connect, and what the access control lets through. Peers on
127.0.0.1, ports free at run time, scouting off.

- TLS: a client that trusts the CA connects; one that trusts another CA does not.
- Mutual TLS: a client without a certificate, or with one of an untrusted CA, is refused.
- The shipped secure example (``zenoh-secure-example.toml``), over plain tcp with
  user-password and over mutual TLS: perception may publish obstacle tracks (by its user
  name, or by its certificate's name) but not commands; the operator may send commands.
- The access control the companion writes for ``[[commands.operators]]``
  (certificate-named operator): anyone's tracks arrive, only the operator's commands do.

"Not delivered" is shown without waiting on time: each round the forbidden put goes first
and an allowed put from the same session second, over the same link, in order; once
several allowed ones arrived, none of the forbidden ones did.
"""

from __future__ import annotations

import copy
import time
import tomllib
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest
import zenoh
from conftest import free_port

from apf_mav.companion.config import config_from_dict
from apf_mav.io.zenoh_io import ZenohSettings, open_session
from apf_mav.paths import config_dir

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

ROUNDS_S = 15.0


def settings(**z: Any) -> ZenohSettings:
    return ZenohSettings.model_validate({"multicast_scouting": False, **z})


@contextmanager
def subscriber(session: zenoh.Session, key: str) -> Iterator[Any]:
    sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(4096))
    try:
        yield sub
    finally:
        sub.undeclare()


def deliveries(sender: zenoh.Session, receiver: zenoh.Session, allowed: str,
               forbidden: str | None = None, wanted: int = 5,
               rounds_s: float = ROUNDS_S) -> tuple[int, int]:
    """(allowed, forbidden) puts that reached ``receiver``: each round puts ``forbidden``
    then ``allowed`` from ``sender``, until ``wanted`` allowed ones arrived or
    ``rounds_s`` passed."""
    got = {allowed: 0, forbidden: 0}
    with subscriber(receiver, allowed) as a, ExitStack() as stack:
        f = stack.enter_context(subscriber(receiver, forbidden)) if forbidden else None
        deadline = time.monotonic() + rounds_s
        n = 0
        while got[allowed] < wanted and time.monotonic() < deadline:
            n += 1
            if forbidden is not None:
                sender.put(forbidden, f"bad{n}".encode())
            sender.put(allowed, f"ok{n}".encode())
            time.sleep(0.02)  # the round's pace, not a synchronisation
            for sub, key in ((a, allowed), (f, forbidden)):
                while sub is not None and sub.try_recv() is not None:
                    got[key] += 1
    return got[allowed], got[forbidden]


def connected(session: zenoh.Session, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.info.peers_zid()) or list(session.info.routers_zid()):
            return True
        time.sleep(0.05)
    return False


def tls_listener(pki: dict[str, Path], endpoint: str, mtls: bool) -> ZenohSettings:
    return settings(listen=[endpoint], tls={
        "root_ca_certificate": str(pki["ca"]), "listen_certificate": str(pki["peer"]),
        "listen_private_key": str(pki["peer-key"]), "enable_mtls": mtls})


def tls_client(pki: dict[str, Path], endpoint: str, ca: str = "ca",
               cert: str | None = None) -> ZenohSettings:
    tls: dict[str, Any] = {"root_ca_certificate": str(pki[ca]), "verify_name_on_connect": True}
    if cert is not None:
        tls.update(connect_certificate=str(pki[cert]), connect_private_key=str(pki[f"{cert}-key"]),
                   enable_mtls=True)
    return settings(connect=[endpoint], tls=tls)


def test_tls_client_that_trusts_the_ca_connects_and_one_that_does_not_is_refused(
        pki: dict[str, Path]) -> None:
    endpoint = f"tls/localhost:{free_port()}"
    with open_session(tls_listener(pki, endpoint, mtls=False)) as server:
        with open_session(tls_client(pki, endpoint)) as good:
            assert deliveries(good, server, "apf/world/obstacles/o1") == (5, 0)
        with open_session(tls_client(pki, endpoint, ca="other-ca")) as rogue:
            assert not connected(rogue, 3.0)  # the good one connected in milliseconds
            assert not list(server.info.peers_zid())


def test_mutual_tls_refuses_a_client_without_a_trusted_certificate(
        pki: dict[str, Path]) -> None:
    endpoint = f"tls/localhost:{free_port()}"
    with open_session(tls_listener(pki, endpoint, mtls=True)) as server:
        with open_session(tls_client(pki, endpoint, cert="perception")) as good:
            assert deliveries(good, server, "apf/world/obstacles/o1") == (5, 0)
        for cert in (None, "rogue"):
            with open_session(tls_client(pki, endpoint, cert=cert)) as bad:
                assert not connected(bad, 3.0), cert
        assert not list(server.info.peers_zid())


def secure_example(pki: dict[str, Path], endpoint: str, plain: bool) -> ZenohSettings:
    """The shipped example's [zenoh] table with this test's files and endpoint (the
    vehicle "vehicle1" listening; over plain tcp without its TLS table)."""
    z = copy.deepcopy(tomllib.loads(
        (config_dir() / "zenoh-secure-example.toml").read_text())["zenoh"])
    z.update(listen=[endpoint], connect=[])
    z["auth"] = {"dictionary_file": str(pki["users"])}
    if plain:
        z.pop("tls")
    else:
        z["tls"].update(root_ca_certificate=str(pki["ca"]),
                        listen_certificate=str(pki["peer"]),
                        listen_private_key=str(pki["peer-key"]))
        for k in ("connect_certificate", "connect_private_key"):
            z["tls"].pop(k)
    return ZenohSettings.model_validate(z)


def user(name: str, endpoint: str, pki: dict[str, Path] | None = None,
         cert: str | None = None) -> ZenohSettings:
    z: dict[str, Any] = {"connect": [endpoint],
                         "auth": {"user": name, "password": f"pw-{name}"}}
    if pki is not None:
        z["tls"] = tls_client(pki, endpoint, cert=cert).tls.model_dump(exclude_none=True)
    return settings(**z)


@pytest.mark.parametrize("plain", [True, False], ids=["tcp+usrpwd", "mtls+usrpwd"])
def test_secure_example_perception_publishes_tracks_but_not_commands(
        pki: dict[str, Path], plain: bool) -> None:
    endpoint = f"{'tcp/127.0.0.1' if plain else 'tls/localhost'}:{free_port()}"
    vehicle = secure_example(pki, endpoint, plain)
    # the companion's own reading of this access control: only the operator commands
    cfg = config_from_dict({"vehicle": {"name": "vehicle1"},
                            "zenoh": vehicle.model_dump(exclude_none=True)}, env={})
    assert cfg.command_authority.accepts
    assert "'operator'" in cfg.command_authority.detail
    command, obstacle = "apf/vehicle1/command", "apf/world/obstacles/o1"
    with open_session(vehicle) as v:
        perception = user("perception", endpoint, None if plain else pki,
                          None if plain else "perception")
        with open_session(perception) as p:
            assert deliveries(p, v, obstacle, forbidden=command) == (5, 0)
        operator = user("operator", endpoint, None if plain else pki,
                        None if plain else "operator")
        with open_session(operator) as o:
            assert deliveries(o, v, command)[0] == 5
            # the operator may not publish obstacles (not its rule)
            assert deliveries(o, v, "apf/vehicle1/goal", forbidden=obstacle) == (5, 0)
        # no credentials (or a wrong password): no session at all
        for bad in (settings(connect=[endpoint], **({} if plain else {
                "tls": tls_client(pki, endpoint, cert="stranger").tls.model_dump(
                    exclude_none=True)})),
                    settings(connect=[endpoint], auth={"user": "perception",
                                                       "password": "wrong"},
                             **({} if plain else {"tls": perception.tls.model_dump(
                                 exclude_none=True)}))):
            with open_session(bad) as b:
                assert not connected(b, 3.0)


def test_secure_example_perception_by_certificate_name_alone(pki: dict[str, Path]) -> None:
    """The perception-cert subject: a session whose certificate names perception may
    publish obstacles whatever user it logs in as (here one in no subject)."""
    endpoint = f"tls/localhost:{free_port()}"
    with open_session(secure_example(pki, endpoint, plain=False)) as v, \
            open_session(user("stranger", endpoint, pki, "perception")) as p:
        assert deliveries(p, v, "apf/world/obstacles/o1", forbidden="apf/vehicle1/command") \
            == (5, 0)
    endpoint = f"tls/localhost:{free_port()}"
    with open_session(secure_example(pki, endpoint, plain=False)) as v, \
            open_session(user("stranger", endpoint, pki, "stranger")) as s:
        # connected (a valid certificate and user) but in no subject: nothing goes through
        # (bounded: the allowed case above delivers within milliseconds)
        assert connected(s, 10.0)
        assert deliveries(s, v, "apf/world/obstacles/o1", wanted=1, rounds_s=3.0) == (0, 0)


def test_the_companions_operator_acl_over_mutual_tls(pki: dict[str, Path]) -> None:
    endpoint = f"tls/localhost:{free_port()}"
    cfg = config_from_dict({
        "vehicle": {"name": "uav1"},
        "zenoh": tls_listener(pki, endpoint, mtls=True).model_dump(exclude_none=True),
        "commands": {"operators": [{"cert_common_names": ["operator.fleet.example"]}]},
    }, env={})
    assert cfg.command_authority.detail.startswith(
        "only cert_common_names operator.fleet.example")
    with open_session(cfg.zenoh) as companion:
        with open_session(tls_client(pki, endpoint, cert="perception")) as p:
            # anyone's tracks arrive (the goal too: the goal gate judges it); no commands
            assert deliveries(p, companion, "apf/world/obstacles/o1",
                              forbidden="apf/uav1/command") == (5, 0)
            assert deliveries(p, companion, "apf/uav1/goal")[0] == 5
            # and nothing off the companion's keys
            assert deliveries(p, companion, "apf/world/obstacles/o2",
                              forbidden="apf/uav2/goal") == (5, 0)
        with open_session(tls_client(pki, endpoint, cert="operator")) as o:
            assert deliveries(o, companion, "apf/uav1/command")[0] == 5
