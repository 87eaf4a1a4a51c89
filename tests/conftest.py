"""Shared fixtures: free loopback ports and isolated Zenoh configurations.

Every network test binds to 127.0.0.1 on ports chosen free at run time, with Zenoh's
multicast scouting off, so tests never see each other or anything else on the machine.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator

import pytest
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


# Property tests are reproducible: the same examples on every run and in CI (a failure
# found once is found again), no wall-clock deadline on a loaded 2-core machine.
settings.register_profile("apf-mav", derandomize=True, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "apf-mav"))
