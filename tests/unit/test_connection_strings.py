"""Connection strings as MAVSDK users write them, parsed once into a ConnectionSpec."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from apf_mav.io.mavlink import LinkSettings, parse_connection_string

pytestmark = pytest.mark.unit

GOOD = [
    # url, scheme, host, port, MAVSDK url
    ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540, "udpin://0.0.0.0:14540"),
    ("udpin://:14540", "udpin", "0.0.0.0", 14540, "udpin://0.0.0.0:14540"),
    ("udpout://127.0.0.1:14580", "udpout", "127.0.0.1", 14580, "udpout://127.0.0.1:14580"),
    ("tcp://127.0.0.1:5760", "tcpout", "127.0.0.1", 5760, "tcpout://127.0.0.1:5760"),
    ("tcpout://localhost:5760", "tcpout", "localhost", 5760, "tcpout://localhost:5760"),
    ("tcpin://0.0.0.0:5761", "tcpin", "0.0.0.0", 5761, "tcpin://0.0.0.0:5761"),
    ("serial:///dev/ttyACM0:921600", "serial", "/dev/ttyACM0", 921600,
     "serial:///dev/ttyACM0:921600"),
    ("serial:///dev/serial/by-id/usb-Holybro:57600", "serial",
     "/dev/serial/by-id/usb-Holybro", 57600, "serial:///dev/serial/by-id/usb-Holybro:57600"),
    ("UDPIN://127.0.0.1:1", "udpin", "127.0.0.1", 1, "udpin://127.0.0.1:1"),
]


@pytest.mark.parametrize(("url", "scheme", "host", "port", "mavsdk"), GOOD)
def test_good_strings(url: str, scheme: str, host: str, port: int, mavsdk: str) -> None:
    spec = parse_connection_string(url)
    assert (spec.scheme, spec.host, spec.port) == (scheme, host, port)
    assert spec.mavsdk_url() == mavsdk


BAD = [
    ("127.0.0.1:14540", "expected one of"),
    ("udp:127.0.0.1:14540", "expected one of"),  # mavutil's own form, not a URL
    ("udpx://127.0.0.1:14540", "unknown scheme 'udpx'"),
    ("udpin://127.0.0.1", "missing a port"),
    ("udpin://127.0.0.1:abc", "missing a port"),
    ("udpin://127.0.0.1:0", "out of range 1..65535"),
    ("udpin://127.0.0.1:70000", "out of range 1..65535"),
    ("udpout://:14540", "needs a host"),
    ("tcp://:5760", "needs a host"),
    ("udpin://bad host:14540", "bad host"),
    ("serial://dev/ttyACM0:921600", "absolute device path"),
    ("serial:///dev/ttyACM0", "missing a baud rate"),
    ("serial:///dev/ttyACM0:10", "out of range"),
    ("", "expected one of"),
]


@pytest.mark.parametrize(("url", "message"), BAD)
def test_bad_strings_say_why(url: str, message: str) -> None:
    with pytest.raises(ValueError, match="bad connection string") as info:
        parse_connection_string(url)
    assert message in str(info.value)
    assert repr(url) in str(info.value)


def test_settings_refuse_a_bad_url_and_unknown_keys() -> None:
    with pytest.raises(ValidationError, match="url"):
        LinkSettings(url="udp:127.0.0.1:14540")
    with pytest.raises(ValidationError, match="signing_key"):
        LinkSettings.model_validate({"signing_key": "x"})


def test_settings_defaults_and_compids() -> None:
    s = LinkSettings()
    assert (s.backend, s.url, s.target_sysid, s.target_compid) == (
        "pymavlink", "udpin://0.0.0.0:14540", 1, 1)
    assert s.resolved_own_compid == 191
    assert LinkSettings(backend="mavsdk").resolved_own_compid == 195
    assert LinkSettings(own_compid=196).resolved_own_compid == 196


def test_mavsdk_with_a_signing_key_is_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="MAVSDK has no message signing"):
        LinkSettings(backend="mavsdk", signing_key_file=tmp_path / "k")
    with pytest.raises(ValidationError, match="MAVSDK has no message signing"):
        LinkSettings(backend="mavsdk", signing_key_env="APF_KEY")


def test_signing_settings_are_consistent(tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="not both"):
        LinkSettings(signing_key_file=tmp_path / "k", signing_key_env="APF_KEY")
    with pytest.raises(ValidationError, match="only makes sense with a signing key"):
        LinkSettings(accept_unsigned=("RADIO_STATUS",))
    with pytest.raises(ValidationError, match="not a MAVLink message name"):
        LinkSettings(signing_key_env="K", accept_unsigned=("radio status",))


def test_url_is_parsed_once_at_validation() -> None:
    """``connection`` is the spec parsed when the settings were validated: the same
    object on every access (the receive loop reads it often), equal to a fresh parse."""
    s = LinkSettings(url="tcp://127.0.0.1:5760")
    assert s.connection is s.connection
    assert s.connection == parse_connection_string("tcp://127.0.0.1:5760")
    assert str(s.connection) == "tcpout://127.0.0.1:5760"


def test_udp_peer_is_parsed_and_checked() -> None:
    s = LinkSettings(url="udpin://0.0.0.0:14540", udp_peer="127.0.0.1:14580")
    assert s.peer == ("127.0.0.1", 14580)
    assert LinkSettings().peer is None
    with pytest.raises(ValidationError, match="bad address"):
        LinkSettings(udp_peer="127.0.0.1")
    with pytest.raises(ValidationError, match="out of range"):
        LinkSettings(udp_peer="127.0.0.1:0")
    with pytest.raises(ValidationError, match="only applies to a udpin"):
        LinkSettings(url="udpout://127.0.0.1:14580", udp_peer="127.0.0.1:14580")
    with pytest.raises(ValidationError, match="not available with backend 'mavsdk'"):
        LinkSettings(backend="mavsdk", udp_peer="127.0.0.1:14580")
