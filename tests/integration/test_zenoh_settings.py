"""ZenohSettings -> zenoh.Config (Zenoh validates each key), the documented secure
example, key helpers, and user-password authentication between two real peers."""

from __future__ import annotations

import json
import time
import tomllib

import pytest
import zenoh
from pydantic import ValidationError

from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import (
    AuthSettings,
    TlsSettings,
    TrackPublisher,
    TrackSubscriber,
    ZenohSettings,
    key_command,
    key_fleet_all,
    key_fleet_state,
    key_goal,
    key_obstacle,
    key_obstacles,
    key_status,
    loopback_settings,
    open_session,
    to_zenoh_config,
)
from apf_mav.paths import config_dir

pytestmark = pytest.mark.integration


def cfg_json(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


def test_defaults_are_a_peer_with_scouting_off_and_no_listener():
    s = ZenohSettings()
    assert (s.mode, s.connect, s.listen, s.multicast_scouting, s.prefix) == \
        ("peer", [], [], False, "apf")
    conf = to_zenoh_config(s)
    assert cfg_json(conf, "mode") == "peer"
    assert cfg_json(conf, "scouting/multicast/enabled") is False
    assert cfg_json(conf, "listen/endpoints") == []


def test_loopback_settings_take_ports_or_endpoints():
    s = loopback_settings(listen=7447, connect=["tcp/127.0.0.1:7448"])
    assert s.listen == ["tcp/127.0.0.1:7447"] and s.connect == ["tcp/127.0.0.1:7448"]
    assert s.multicast_scouting is False


@pytest.mark.parametrize(("data", "words"), [
    ({"mode": "mesh"}, "mode"),
    ({"listen": ["127.0.0.1:7447"]}, "not of the form <protocol>/<address>"),
    ({"mode": "client"}, "needs a router endpoint in connect"),
    ({"prefix": "apf/**"}, "prefix"),
    ({"scouting": True}, "scouting"),
    ({"tls": {"listen_certificate": "a.pem"}}, "listen_certificate and listen_private_key"),
    ({"tls": {"enable_mtls": True}}, "enable_mtls needs root_ca_certificate"),
    ({"tls": {"cafile": "x"}}, "cafile"),
    ({"auth": {"user": "u"}}, "user and a password"),
    ({"auth": {"user": "u", "password": "p", "password_env": "P"}}, "not both"),
    ({"auth": {}}, "dictionary_file"),
])
def test_bad_settings_are_refused_by_name(data, words):
    with pytest.raises(ValidationError, match=words):
        ZenohSettings.model_validate(data)


def test_tls_fields_go_to_zenohs_tls_section():
    tls = TlsSettings(root_ca_certificate="/ca.pem", connect_certificate="/c.pem",
                      connect_private_key="/c-key.pem", enable_mtls=True)
    conf = to_zenoh_config(ZenohSettings(connect=["tls/10.0.0.1:7447"], tls=tls))
    got = cfg_json(conf, "transport/link/tls")
    assert (got["root_ca_certificate"], got["connect_certificate"], got["connect_private_key"],
            got["enable_mtls"], got["listen_certificate"]) == \
        ("/ca.pem", "/c.pem", "/c-key.pem", True, None)


def test_password_from_the_environment(monkeypatch):
    s = ZenohSettings(auth=AuthSettings(user="v1", password_env="APF_TEST_ZPW"))
    monkeypatch.delenv("APF_TEST_ZPW", raising=False)
    with pytest.raises(ValueError, match="APF_TEST_ZPW"):
        to_zenoh_config(s)
    monkeypatch.setenv("APF_TEST_ZPW", "s3cret")
    conf = to_zenoh_config(s)
    assert cfg_json(conf, "transport/auth/usrpwd/user") == "v1"
    assert cfg_json(conf, "transport/auth/usrpwd/password") == "s3cret"
    assert "s3cret" not in repr(ZenohSettings(auth=AuthSettings(user="v", password="s3cret")))


def test_documented_secure_example_builds_a_zenoh_config(monkeypatch):
    monkeypatch.setenv("APF_ZENOH_PASSWORD", "from-env")
    data = tomllib.loads((config_dir() / "zenoh-secure-example.toml").read_text())
    s = ZenohSettings.model_validate(data["zenoh"])
    conf = to_zenoh_config(s)
    assert cfg_json(conf, "listen/endpoints") == ["tls/0.0.0.0:7447"]
    assert cfg_json(conf, "transport/link/tls/enable_mtls") is True
    assert cfg_json(conf, "transport/link/tls/root_ca_certificate") == "/etc/apf-mav/tls/ca.pem"
    assert cfg_json(conf, "transport/auth/usrpwd/password") == "from-env"
    acl = cfg_json(conf, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert [r["id"] for r in acl["rules"]] == ["obstacle-tracks", "goal-and-commands", "fleet"]


def test_zenoh_refuses_a_bad_access_control_and_we_say_where():
    s = ZenohSettings(access_control={"enabled": True, "rules": [
        {"id": "r", "messages": ["fly"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": ["apf/**"]}]})
    with pytest.raises(ValueError, match=r"zenoh config access_control: .*unknown variant `fly`"):
        to_zenoh_config(s)


def test_native_config_file_is_the_base_and_explicit_fields_override(tmp_path):
    native = tmp_path / "zenoh.json5"
    native.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] },'
                      ' scouting: { multicast: { enabled: true } } }')
    s = ZenohSettings(zenoh_config_file=native, multicast_scouting=False)
    conf = to_zenoh_config(s)
    assert cfg_json(conf, "mode") == "client"  # from the file
    assert cfg_json(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert cfg_json(conf, "scouting/multicast/enabled") is False  # set explicitly


def test_key_helpers():
    assert key_goal("apf", "v1") == "apf/v1/goal"
    assert key_obstacles("apf") == "apf/world/obstacles/**"
    assert key_obstacle("site/apf", "o7") == "site/apf/world/obstacles/o7"
    assert key_fleet_state("apf", "v2") == "apf/fleet/v2/state"
    assert key_fleet_all("apf") == "apf/fleet/*/state"
    assert key_status("apf", "v1") == "apf/v1/status"
    assert key_command("apf", "v1") == "apf/v1/command"
    for bad in ("", "a/b", "*", "v 1", "$x"):
        with pytest.raises(ValueError, match="one key chunk"):
            key_goal("apf", bad)


def _exchange(listen_auth: AuthSettings, connect_auth: AuthSettings, endpoint: str,
              wait_s: float) -> list[str]:
    """Open two peers with these credentials; return the ids of tracks that got through."""
    got: list[str] = []
    with open_session(ZenohSettings(listen=[endpoint], auth=listen_auth)) as a, \
            open_session(ZenohSettings(connect=[endpoint], auth=connect_auth)) as b, \
            TrackSubscriber(a, [key_obstacles("apf")]) as sub, \
            TrackPublisher(b, key_obstacle("apf", "o1")) as pub:
        if pub.wait_matched(wait_s):
            deadline = time.monotonic() + 20.0
            while not got and time.monotonic() < deadline:
                pub.put(encode_track("o1", "obstacle", [0, 0, 0], stamp=time.time()))
                time.sleep(0.05)
                for _key, payload, recv_s in sub.drain():
                    got += [d.measurement.track_id for d in decode(payload, recv_s)
                            if d.measurement is not None]
    return got


def test_user_password_authentication_between_real_peers(tmp_path, zenoh_endpoint):
    users = tmp_path / "users.txt"
    users.write_text("perception:right-password\n")
    accept = AuthSettings(dictionary_file=str(users))
    assert _exchange(accept, AuthSettings(user="perception", password="right-password"),
                     zenoh_endpoint, wait_s=20.0) == ["o1"]


def test_wrong_password_is_refused(tmp_path, zenoh_endpoint):
    """With a wrong password the peers never connect: nothing matches within 3 s (the
    right password connects in milliseconds, above)."""
    users = tmp_path / "users.txt"
    users.write_text("perception:right-password\n")
    accept = AuthSettings(dictionary_file=str(users))
    assert _exchange(accept, AuthSettings(user="perception", password="wrong"),
                     zenoh_endpoint, wait_s=3.0) == []


def test_unreadable_native_config_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match=r"zenoh config file .*broken.json5"):
        to_zenoh_config(ZenohSettings(zenoh_config_file=bad))


def test_message_size_cap_and_no_shared_memory_always_apply(tmp_path):
    conf = to_zenoh_config(ZenohSettings())
    assert cfg_json(conf, "transport/link/rx/max_message_size") == 131072
    assert cfg_json(conf, "transport/shared_memory/enabled") is False
    native = tmp_path / "zenoh.json5"
    native.write_text("{ transport: { link: { rx: { max_message_size: 1073741824 } },"
                      " shared_memory: { enabled: true } } }")
    conf = to_zenoh_config(ZenohSettings(zenoh_config_file=native))
    assert cfg_json(conf, "transport/link/rx/max_message_size") == 131072
    assert cfg_json(conf, "transport/shared_memory/enabled") is False
    with pytest.raises(ValidationError, match="max_message_size"):
        ZenohSettings(max_message_size=1000)  # a track message may be 64 KiB


def test_an_oversized_sample_is_dropped_by_zenoh_and_the_session_lives_on(zenoh_endpoint):
    """Issue 12 item 8: a 10 MB sample (from a peer with shared memory on, Zenoh's
    default) never reaches the subscriber of a session with our settings; a 100 kB one
    and a small one after it do."""
    sender = zenoh.Config()
    sender.insert_json5("connect/endpoints", json.dumps([zenoh_endpoint]))
    sender.insert_json5("scouting/multicast/enabled", "false")
    with open_session(ZenohSettings(listen=[zenoh_endpoint])) as receiver, \
            zenoh.open(sender) as big_sender, \
            TrackSubscriber(receiver, ["apf/world/obstacles/**"]) as sub:
        got: list[int] = []
        deadline = time.monotonic() + 20.0
        while 1 not in got and time.monotonic() < deadline:
            big_sender.put("apf/world/obstacles/big", b"x" * (10 * 1024 * 1024))
            big_sender.put("apf/world/obstacles/mid", b"y" * 100_000)
            big_sender.put("apf/world/obstacles/small", b"z")
            time.sleep(0.05)  # the sender's pace
            got += [len(p) for _, p, _ in sub.drain()]
        assert 1 in got and 100_000 in got
        assert max(got) < 131072
