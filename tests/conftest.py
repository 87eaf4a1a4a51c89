"""Shared fixtures: free loopback ports and isolated Zenoh configurations.

Every network test binds to 127.0.0.1 on ports chosen free at run time, with Zenoh's
multicast scouting off, so tests never see each other or anything else on the machine.
The TLS tests share one throw-away PKI per test (:func:`pki`).
"""

from __future__ import annotations

import fcntl
import os
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import trustme
from hypothesis import settings


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port that is free on 127.0.0.1 right now (TCP by default, UDP with SOCK_DGRAM)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@pytest.fixture
def tcp_port() -> int:
    return free_port()


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


@pytest.fixture
def zenoh_endpoint(tcp_port: int) -> Iterator[str]:
    """A ``tcp/127.0.0.1:<port>`` endpoint for one test's peers to meet on."""
    yield f"tcp/127.0.0.1:{tcp_port}"


@pytest.fixture(scope="session", autouse=True)
def _flight_logs_in_a_temporary_state_dir(tmp_path_factory: pytest.TempPathFactory,
                                          ) -> Iterator[None]:
    """``apf-mav run`` logs every flight by default into the user's state directory
    (``[log]``): the daemons the tests start log into a temporary one instead."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("xdg-state")))
        mp.delenv("STATE_DIRECTORY", raising=False)
        yield


@pytest.fixture(autouse=True)
def _solo_runs_alone(request: pytest.FixtureRequest,
                    tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Under pytest-xdist, a test marked ``solo`` runs with no other test running on any
    worker: it holds a file lock exclusively, every other test holds it shared (a reader-
    writer lock across the workers' processes). A solo test announces itself first
    (``solo-waiting-<worker>``), and no other test starts while one waits, so it is not
    starved. Without xdist (``-n 0``) there is nothing beside it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        yield
        return
    root = tmp_path_factory.getbasetemp().parent  # shared by the run's workers
    solo = request.node.get_closest_marker("solo") is not None
    waiting = root / f"solo-waiting-{worker}"
    with open(root / "solo.lock", "a+") as lock:
        if solo:
            waiting.touch()
            try:
                fcntl.flock(lock, fcntl.LOCK_EX)
            finally:
                waiting.unlink(missing_ok=True)
        else:
            pause = threading.Event()
            while any(root.glob("solo-waiting-*")):  # a solo test is next: let it go first
                pause.wait(0.05)
            fcntl.flock(lock, fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


# name -> the certificate's host / common name
PKI_NAMES = {"router": "localhost", "peer": "localhost", "uav1": "uav1.fleet.example",
             "uav2": "uav2.fleet.example", "vehicle1": "vehicle1.fleet.example",
             "perception": "perception.fleet.example", "operator": "operator.fleet.example",
             "stranger": "stranger.elsewhere.example"}


@pytest.fixture
def pki(tmp_path: Path) -> dict[str, Path]:
    """A throw-away CA with a certificate and key per name of :data:`PKI_NAMES` (files
    ``<name>.pem``, ``<name>-key.pem``), ``ca`` (its certificate), ``other-ca`` (a CA
    nobody trusts, with ``rogue`` / ``rogue-key`` issued by it for localhost) and
    ``users`` (a user-password dictionary: ``<name>:pw-<name>`` for every name)."""
    ca, other = trustme.CA(), trustme.CA()
    files = {"ca": tmp_path / "ca.pem", "other-ca": tmp_path / "other-ca.pem"}
    ca.cert_pem.write_to_path(str(files["ca"]))
    other.cert_pem.write_to_path(str(files["other-ca"]))
    issued = [(name, host, ca) for name, host in PKI_NAMES.items()]
    for name, host, issuer in [*issued, ("rogue", "localhost", other)]:
        cert = issuer.issue_cert(host, common_name=host)
        files[name] = tmp_path / f"{name}.pem"
        files[f"{name}-key"] = tmp_path / f"{name}-key.pem"
        cert.cert_chain_pems[0].write_to_path(str(files[name]))
        cert.private_key_pem.write_to_path(str(files[f"{name}-key"]))
    files["users"] = tmp_path / "users.txt"
    files["users"].write_text("".join(f"{n}:pw-{n}\n" for n in PKI_NAMES))
    return files


# Property tests are reproducible: the same examples on every run and in CI (a failure
# found once is found again), no wall-clock deadline on a loaded 2-core machine.
settings.register_profile("apf-mav", derandomize=True, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "apf-mav"))
