"""The resource half of config validation (issue 12 item 5), in-process: files, PEM pairs,
key files, environment variables, booleans where numbers go, endpoint syntax, and Zenoh's
own checks on a probe session. ``tests/hostile/test_config_corpus.py`` runs a corpus of
broken files through ``apf-mav config check`` and ``apf-mav run`` and finds them agree."""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Any

import pytest
import trustme

from apf_mav.companion.config import ConfigError, config_from_dict, read_toml
from apf_mav.companion.preflight import companion_problems, load_config
from apf_mav.demo.configs import to_toml
from apf_mav.io.zenoh_preflight import zenoh_problems
from apf_mav.io.zenoh_settings import ZenohSettings, endpoint_problem

pytestmark = pytest.mark.unit


@pytest.fixture
def pem(tmp_path: Path) -> dict[str, Path]:
    ca = trustme.CA()
    out = {"ca": tmp_path / "ca.pem", "cert": tmp_path / "c.pem", "key": tmp_path / "k.pem",
           "other_key": tmp_path / "k2.pem"}
    ca.cert_pem.write_to_path(str(out["ca"]))
    leaf = ca.issue_cert("uav1.fleet.example")
    leaf.cert_chain_pems[0].write_to_path(str(out["cert"]))
    leaf.private_key_pem.write_to_path(str(out["key"]))
    ca.issue_cert("other").private_key_pem.write_to_path(str(out["other_key"]))
    return out


def problems(z: dict[str, Any]) -> list[tuple[str, str]]:
    return zenoh_problems(ZenohSettings.model_validate(z))


def test_tls_files_exist_parse_and_match(pem: dict[str, Path], tmp_path: Path) -> None:
    good = {"root_ca_certificate": str(pem["ca"]), "connect_certificate": str(pem["cert"]),
            "connect_private_key": str(pem["key"]), "enable_mtls": True}
    assert problems({"tls": good}) == []
    mismatch = problems({"tls": {**good, "connect_private_key": str(pem["other_key"])}})
    assert [p[0] for p in mismatch] == ["zenoh.tls.connect_certificate"]
    assert "do not match" in mismatch[0][1]
    missing = problems({"tls": {**good, "root_ca_certificate": str(tmp_path / "nope.pem")}})
    assert missing == [("zenoh.tls.root_ca_certificate",
                        f"CA certificate {tmp_path / 'nope.pem'} does not exist (create it, "
                        "or point the key at the file)")]
    (tmp_path / "junk.pem").write_bytes(b"not a certificate")
    junk = problems({"tls": {**good, "root_ca_certificate": str(tmp_path / "junk.pem")}})
    assert junk[0][0] == "zenoh.tls.root_ca_certificate" and "not a PEM" in junk[0][1]
    listen = problems({"listen": ["tls/127.0.0.1:7447"],
                       "tls": {"root_ca_certificate": str(pem["ca"])}})
    assert listen[0][0] == "zenoh.tls.listen_certificate"


def test_auth_dictionary_and_password_variable(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    users = tmp_path / "users.txt"
    users.write_text("operator:pw\n\nperception:pw2\n")
    assert problems({"auth": {"dictionary_file": str(users)}}) == []
    users.write_text("operator:pw\njust-a-name\n")
    assert problems({"auth": {"dictionary_file": str(users)}}) == [
        ("zenoh.auth.dictionary_file", f"{users}: line 2 is not user:password (one "
                                       "user:password per line)")]
    monkeypatch.delenv("APF_TEST_NOPE", raising=False)
    assert problems({"auth": {"user": "u", "password_env": "APF_TEST_NOPE"}})[0][0] == \
        "zenoh.auth.password_env"
    monkeypatch.setenv("APF_TEST_NOPE", "secret")
    assert problems({"auth": {"user": "u", "password_env": "APF_TEST_NOPE"}}) == []


def test_zenoh_itself_judges_the_access_control_on_a_probe_session() -> None:
    rule = {"id": "r", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": ["apf/**"]}
    cases = [
        ({"enabled": "yes"}, "expected a boolean"),
        ({"enabled": True, "rules": 5}, "expected a sequence"),
        ({"enabled": True, "rules": [rule]}, "must be provided"),
        ({"enabled": True, "rules": [rule], "subjects": [{"id": "s", "usernames": ["u"]}],
          "policies": [{"rules": ["nope"], "subjects": ["s"]}]}, "Rule 'nope'"),
        ({"enabled": True, "rules": [rule, rule], "subjects": [{"id": "s"}],
          "policies": [{"rules": ["r"], "subjects": ["s"]}]}, "must be unique"),
    ]
    for acl, words in cases:
        found = problems({"access_control": acl})
        assert len(found) == 1 and found[0][0] == "zenoh.access_control", (acl, found)
        assert words in found[0][1] and "/root/.cargo" not in found[0][1], found


def test_endpoints_are_checked_when_the_settings_are_read() -> None:
    assert endpoint_problem("tcp/127.0.0.1:7447", listen=False) is None
    assert endpoint_problem("tcp/0.0.0.0:0", listen=True) is None
    assert "out of range 1..65535" in (endpoint_problem("tcp/127.0.0.1:0", listen=False) or "")
    assert "out of range 0..65535" in (endpoint_problem("tcp/h:99999", listen=True) or "")
    assert "unknown protocol 'tpc'" in (endpoint_problem("tpc/h:1", listen=True) or "")
    assert "HOST:PORT" in (endpoint_problem("tls/router", listen=False) or "")
    assert endpoint_problem("tcp/[::1]:7447#iface=lo", listen=True) is None


def base(tmp_path: Path) -> dict[str, Any]:
    return {"vehicle": {"name": "uav1"},
            "mavlink": {"url": "udpin://127.0.0.1:14999"},
            "zenoh": {"listen": ["tcp/127.0.0.1:17447"]}}


def test_booleans_where_numbers_go_are_refused_by_name(tmp_path: Path) -> None:
    data = base(tmp_path)
    data["mavlink"]["target_sysid"] = True
    data["loop"] = {"rate_hz": False}
    data["commands"] = {"operators": [{"interfaces": ["lo"]}]}
    data["zenoh"]["max_message_size"] = True
    with pytest.raises(ConfigError) as err:
        config_from_dict(data, env={})
    got = dict(err.value.problems)
    assert got["mavlink.target_sysid"] == "expected a number, got true (a boolean)"
    assert got["loop.rate_hz"] == "expected a number, got false (a boolean)"
    assert "zenoh.max_message_size" in got
    # a boolean key that takes a boolean is fine
    ok = base(tmp_path)
    ok["loop"] = {"accel_feedforward": False}
    assert config_from_dict(ok, env={}).loop.accel_feedforward is False


def test_signing_key_file_and_serial_device(tmp_path: Path) -> None:
    data = base(tmp_path)
    key = tmp_path / "mavlink.key"
    key.write_text(secrets.token_hex(32))
    key.chmod(0o644)
    data["mavlink"]["signing_key_file"] = str(key)
    cfg = config_from_dict(data, env={})
    assert [p[0] for p in companion_problems(cfg)] == ["mavlink.signing_key_file"]
    assert "chmod 600" in companion_problems(cfg)[0][1]
    key.chmod(0o600)
    assert companion_problems(cfg) == []
    key.write_text("short")
    assert "32 raw bytes or 64 hex digits" in companion_problems(cfg)[0][1]
    serial = base(tmp_path)
    serial["mavlink"]["url"] = f"serial://{tmp_path}/ttyNOPE:921600"
    found = companion_problems(config_from_dict(serial, env={}))
    assert found[0][0] == "mavlink.url" and "does not exist" in found[0][1]


@pytest.mark.parametrize(("content", "words"), [
    (None, "is a directory"),
    ("[vehicle]\nname = 'u'\n".encode("utf-16"), "UTF-16"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "not UTF-8"),
    (b"[vehicle]\x00name = 'u'\n", "NUL bytes"),
    (b"[vehicle\nname=", "not valid TOML"),
])
def test_a_file_that_is_not_utf8_toml_is_named_for_what_it_is(
        tmp_path: Path, content: bytes | None, words: str) -> None:
    path = tmp_path / "c.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        read_toml(path)
    assert err.value.problems[0][0] == "(file)" and words in err.value.problems[0][1]


def test_a_utf8_bom_is_read(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_bytes(b"\xef\xbb\xbf" + to_toml(base(tmp_path)).encode())
    assert load_config(path).vehicle.name == "uav1"
