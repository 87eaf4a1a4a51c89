"""Issue 12 item 5: ``apf-mav config check`` passes only configs that ``apf-mav run`` accepts.

A corpus of broken configs (each a small change to a valid base, or a file that is not a
config at all), every one run through ``apf-mav config check FILE`` and through ``apf-mav
run --config FILE`` (``apf-mav router --config FILE`` for router files) as separate
processes, against nothing (free loopback ports; no autopilot, no router): both must exit
2 at validation, with no traceback, each naming the key and saying what to do. The valid
base itself passes the check and runs (it is stopped with SIGTERM once it is up).
"""

from __future__ import annotations

import copy
import os
import secrets
import signal
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import trustme
from conftest import free_port, free_udp_port

from apf_mav.demo.configs import to_toml

pytestmark = [pytest.mark.hostile, pytest.mark.timeout(300)]

Data = dict[str, Any]


def base() -> Data:
    return {"vehicle": {"name": "uav1"},
            "mavlink": {"url": f"udpin://127.0.0.1:{free_udp_port()}"},
            "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
            "commands": {"operators": [{"interfaces": ["lo"]}]}}


def router_base() -> Data:
    return {"router": {"name": "r"}, "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]}}


RULE = {"id": "r", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
        "key_exprs": ["apf/**"]}


@dataclass(frozen=True)
class Case:
    """``change(data, tmp)`` edits a copy of the base (or returns raw bytes, or a path
    that is to be a directory); the outputs must name ``key`` and contain ``hint``."""

    name: str
    change: Callable[[Data, Path], Any]
    key: str
    hint: str
    router: bool = False


def _set(path: str, value: Any) -> Callable[[Data, Path], None]:
    def change(data: Data, tmp: Path) -> None:
        *tables, key = path.split(".")
        node = data
        for t in tables:
            node = node.setdefault(t, {})
        node[key] = value(tmp) if callable(value) else value
    return change


def _acl(acl: Data) -> Callable[[Data, Path], None]:
    """A hand-written access control (so no [[commands.operators]] beside it)."""
    def change(data: Data, tmp: Path) -> None:
        data.pop("commands", None)
        data["zenoh"]["access_control"] = acl
    return change


def _key_file(mode: int, text: str) -> Callable[[Path], str]:
    def make(tmp: Path) -> str:
        path = tmp / "mavlink.key"
        path.write_text(text)
        path.chmod(mode)
        return str(path)
    return make


def _pem(tmp: Path, mismatched: bool) -> Data:
    ca = trustme.CA()
    ca.cert_pem.write_to_path(str(tmp / "ca.pem"))
    leaf, other = ca.issue_cert("uav1.fleet.example"), ca.issue_cert("x")
    leaf.cert_chain_pems[0].write_to_path(str(tmp / "uav1.pem"))
    (other if mismatched else leaf).private_key_pem.write_to_path(str(tmp / "uav1-key.pem"))
    return {"root_ca_certificate": str(tmp / "ca.pem"),
            "connect_certificate": str(tmp / "uav1.pem"),
            "connect_private_key": str(tmp / "uav1-key.pem"), "enable_mtls": True}


def _file(text: str, name: str) -> Callable[[Path], str]:
    def make(tmp: Path) -> str:
        (tmp / name).write_text(text)
        return str(tmp / name)
    return make


CASES = [
    Case("acl: enabled is a string", _acl({"enabled": "yes"}),
         "zenoh.access_control", "expected a boolean"),
    Case("acl: rules is a number", _acl({"enabled": True, "rules": 5}),
         "zenoh.access_control", "expected a sequence"),
    Case("acl: rules without subjects and policies",
         _acl({"enabled": True, "rules": [RULE]}),
         "zenoh.access_control", "must be provided"),
    Case("acl: a policy names a rule that does not exist",
         _acl({"enabled": True, "rules": [RULE], "subjects": [{"id": "s", "usernames": ["u"]}],
               "policies": [{"rules": ["nope"], "subjects": ["s"]}]}),
         "zenoh.access_control", "does not exist"),
    Case("acl: unknown message type",
         _acl({"enabled": True, "rules": [{**RULE, "messages": ["fly"]}],
               "subjects": [{"id": "s"}], "policies": [{"rules": ["r"], "subjects": ["s"]}]}),
         "zenoh.access_control", "unknown variant"),
    Case("signing key file missing", _set("mavlink.signing_key_file",
                                          lambda t: str(t / "nope.key")),
         "mavlink.signing_key_file", "No such file"),
    Case("signing key file readable by others",
         _set("mavlink.signing_key_file", _key_file(0o644, secrets.token_hex(32))),
         "mavlink.signing_key_file", "chmod 600"),
    Case("signing key file of the wrong length",
         _set("mavlink.signing_key_file", _key_file(0o600, "abc123")),
         "mavlink.signing_key_file", "64 hex digits"),
    Case("signing key variable unset", _set("mavlink.signing_key_env", "APF_CORPUS_UNSET"),
         "mavlink.signing_key_env", "is not set"),
    Case("target_sysid = true", _set("mavlink.target_sysid", True), "mavlink.target_sysid",
         "expected a number"),
    Case("loop.rate_hz = false", _set("loop.rate_hz", False), "loop.rate_hz",
         "expected a number"),
    Case("zenoh listen port 99999", _set("zenoh.listen", ["tcp/127.0.0.1:99999"]),
         "zenoh.listen", "out of range 0..65535"),
    Case("zenoh connect port 0", _set("zenoh.connect", ["tcp/127.0.0.1:0"]),
         "zenoh.connect", "out of range 1..65535"),
    Case("zenoh endpoint protocol misspelt", _set("zenoh.listen", ["tpc/127.0.0.1:7447"]),
         "zenoh.listen", "unknown protocol"),
    Case("mavlink url port 70000", _set("mavlink.url", "udpin://127.0.0.1:70000"),
         "mavlink.url", "out of range 1..65535"),
    Case("mavlink serial device missing", _set("mavlink.url", "serial:///dev/ttyNOPE9:921600"),
         "mavlink.url", "does not exist"),
    Case("TLS CA file missing", _set("zenoh.tls", lambda t: {
        **_pem(t, False), "root_ca_certificate": str(t / "missing-ca.pem")}),
        "zenoh.tls.root_ca_certificate", "does not exist"),
    Case("TLS certificate and key do not match", _set("zenoh.tls", lambda t: _pem(t, True)),
         "zenoh.tls.connect_certificate", "do not match"),
    Case("TLS listen endpoint without a certificate",
         _set("zenoh.listen", [f"tls/127.0.0.1:{free_port()}"]),
         "zenoh.tls", "needs [zenoh.tls] with listen_certificate"),
    Case("password variable unset", _set("zenoh.auth", {"user": "uav1",
                                                        "password_env": "APF_CORPUS_UNSET"}),
         "zenoh.auth.password_env", "is not set"),
    Case("user-password dictionary missing",
         _set("zenoh.auth", lambda t: {"dictionary_file": str(t / "users.txt")}),
         "zenoh.auth.dictionary_file", "does not exist"),
    Case("native zenoh config file missing",
         _set("zenoh.zenoh_config_file", lambda t: str(t / "zenoh.json5")),
         "zenoh.zenoh_config_file", "does not exist"),
    Case("native zenoh config file broken",
         _set("zenoh.zenoh_config_file", _file("{ mode: ", "zenoh.json5")),
         "zenoh.zenoh_config_file", "zenoh config file"),
    Case("commands via a router, in peer mode", _set("commands", {"accept": "router"}),
         "commands.accept", "client"),
    Case("an operator that names nobody", _set("commands.operators", [{}]),
         "commands.operators.0", "would be anyone"),
    Case("goal reacquired before the goal failsafe", _set("goal.reacquire_after_s", 0.5),
         "goal.reacquire_after_s", "longer than failsafe.goal_stale_s"),
    Case("unknown key", _set("loop.rate", 20.0), "loop.rate", "unknown key"),
    Case("environment variable unset", _set("vehicle.name", "${APF_CORPUS_UNSET}"),
         "vehicle.name", "APF_CORPUS_UNSET is not set"),
    Case("a directory", lambda d, t: "dir", "(file)", "is a directory"),
    Case("binary garbage", lambda d, t: bytes(range(256)),
         "(file)", "give the path of a UTF-8 TOML"),
    Case("UTF-16 text", lambda d, t: to_toml(d).encode("utf-16"), "(file)", "save it as UTF-8"),
    Case("not TOML", lambda d, t: b"[vehicle\nname = ", "(file)", "not valid TOML"),
    Case("missing file", lambda d, t: "missing", "(file)", "no such"),
    Case("router: listen port 99999", _set("zenoh.listen", ["tcp/127.0.0.1:99999"]),
         "zenoh.listen", "out of range", router=True),
    Case("router: access control garbage", _acl({"enabled": 1}),
         "zenoh.access_control", "expected a boolean", router=True),
    Case("router: dictionary missing",
         _set("zenoh.auth", lambda t: {"dictionary_file": str(t / "users.txt")}),
         "zenoh.auth.dictionary_file", "does not exist", router=True),
]


def _write(case: Case, tmp: Path) -> Path:
    data = copy.deepcopy(router_base() if case.router else base())
    out = case.change(data, tmp)
    path = tmp / "config.toml"
    if out == "dir":
        path.mkdir()
    elif out == "missing":
        pass
    elif isinstance(out, bytes):
        path.write_bytes(out)
    else:
        path.write_text(to_toml(data))
    return path


def _env() -> dict[str, str]:
    """This process's environment (a temporary state directory for flight logs: the
    conftest's), without the variables the corpus names as unset."""
    return {k: v for k, v in os.environ.items() if not k.startswith("APF_CORPUS")}


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav", *args], capture_output=True,
                          text=True, timeout=60, check=False, env=_env())


def test_check_and_run_agree_on_every_broken_config(tmp_path: Path) -> None:
    assert len(CASES) >= 25
    jobs = []
    for i, case in enumerate(CASES):
        tmp = tmp_path / f"case{i:02d}"
        tmp.mkdir()
        path = _write(case, tmp)
        runner = ["router", "--config", str(path)] if case.router else \
            ["run", "--config", str(path)]
        jobs.append((case, ["config", "check", str(path)], runner))
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = [(case, pool.submit(_run, check), pool.submit(_run, run))
                   for case, check, run in jobs]
        disagreements = []
        for case, check_f, run_f in results:
            check, run = check_f.result(), run_f.result()
            for what, res in (("check", check), ("run", run)):
                text = res.stdout + res.stderr
                if res.returncode != 2 or "Traceback" in text or case.key not in text \
                        or case.hint not in text:
                    disagreements.append(f"{case.name} / {what}: exit {res.returncode}\n"
                                         f"{text[-600:]}")
    assert not disagreements, "\n\n".join(disagreements)


def test_the_valid_base_passes_the_check_and_runs(tmp_path: Path) -> None:
    path = tmp_path / "config.toml"
    path.write_text(to_toml(base()))
    check = _run(["config", "check", str(path)])
    assert check.returncode == 0, check.stderr
    assert "commands  accepted from only interfaces lo" in check.stdout
    proc = subprocess.Popen([sys.executable, "-m", "apf_mav", "run", "--config", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=_env())
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:  # up once the loop says its first state
            lines.append(line)
            if "state - -> WAIT_AUTOPILOT" in line:
                break
        assert any("companion uav1 up" in ln for ln in lines), lines
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, "".join(lines) + out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
