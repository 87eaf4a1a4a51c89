"""What a Zenoh session would refuse at open, found before it is opened.

:func:`zenoh_problems` is the resource half of validating a ``[zenoh]`` table (the keys
and values are :class:`~apf_mav.io.zenoh_settings.ZenohSettings`' job): the files it names
exist and are what they claim (PEM certificates and keys, with each certificate matching
its key; the user-password dictionary), the password variable is set, the native config
file loads, Zenoh accepts every value (``zenoh.Config``), and a **probe session** opens
with the same configuration minus every endpoint (peer mode, no listen, no connect, no
scouting: nothing is bound or contacted): Zenoh checks the access control's cross
references (rule and subject ids, empty names, the three lists all given) and loads the
user-password dictionary only when a session opens, so the probe is how ``apf-mav config
check`` and ``apf-mav run`` ask Zenoh itself, in milliseconds.
"""

from __future__ import annotations

import os
import ssl
from pathlib import Path

import zenoh

from apf_mav.io.zenoh_settings import ZenohSettings, clean_zenoh_error, to_zenoh_config

__all__ = ["file_problem", "probe", "zenoh_problems"]

Problem = tuple[str, str]


def file_problem(path: str | Path, what: str) -> str | None:
    """Why ``path`` is not a readable regular file, or None."""
    p = Path(path)
    try:
        if not p.exists():
            return f"{what} {p} does not exist (create it, or point the key at the file)"
        if not p.is_file():
            return f"{what} {p} is not a regular file"
        with p.open("rb") as f:
            f.read(1)
    except OSError as exc:
        return f"{what} {p} cannot be read ({exc.strerror}); check its permissions"
    return None


def _tls_problems(z: ZenohSettings, where: str) -> list[Problem]:
    tls = z.tls
    secured = [ep for ep in z.listen if ep.startswith(("tls/", "quic/"))]
    if tls is None:
        return [(f"{where}.tls", f"the listen endpoint {secured[0]} needs [{where}.tls] with "
                 "listen_certificate and listen_private_key")] if secured else []
    out: list[Problem] = []
    ca = tls.root_ca_certificate
    if ca is not None:
        problem = file_problem(ca, "CA certificate")
        if problem is None:
            try:
                ssl.create_default_context(cafile=ca)
            except (ssl.SSLError, ValueError) as exc:
                problem = (f"{ca} is not a PEM CA certificate ({exc}); give the fleet CA's "
                           "certificate in PEM")
        if problem is not None:
            out.append((f"{where}.tls.root_ca_certificate", problem))
    for side in ("listen", "connect"):
        cert = getattr(tls, f"{side}_certificate")
        key = getattr(tls, f"{side}_private_key")
        if cert is None or key is None:
            continue
        bad = [(f"{where}.tls.{side}_{name}", p) for name, path, what in (
            ("certificate", cert, "certificate"), ("private_key", key, "private key"))
            if (p := file_problem(path, what)) is not None]
        if not bad:
            try:
                ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(cert, key)
            except (ssl.SSLError, ValueError, OSError) as exc:
                bad = [(f"{where}.tls.{side}_certificate",
                        f"{cert} with key {key}: not a PEM certificate and its private key, "
                        f"or they do not match ({exc})")]
        out += bad
    if secured and tls.listen_certificate is None:
        out.append((f"{where}.tls.listen_certificate", f"the listen endpoint {secured[0]} "
                    "needs listen_certificate and listen_private_key"))
    return out


def _auth_problems(z: ZenohSettings, where: str) -> list[Problem]:
    auth = z.auth
    if auth is None:
        return []
    out: list[Problem] = []
    if auth.password_env is not None and auth.password_env not in os.environ:
        out.append((f"{where}.auth.password_env", f"environment variable {auth.password_env} "
                    "is not set (set it, e.g. in the systemd unit's EnvironmentFile)"))
    if auth.dictionary_file is not None:
        problem = file_problem(auth.dictionary_file, "user-password dictionary")
        if problem is None:
            lines = Path(auth.dictionary_file).read_bytes().splitlines()
            bad = [i + 1 for i, line in enumerate(lines)
                   if line.strip() and b":" not in line.strip()[1:]]
            if bad:
                problem = (f"{auth.dictionary_file}: line {bad[0]} is not user:password "
                           "(one user:password per line)")
        if problem is not None:
            out.append((f"{where}.auth.dictionary_file", problem))
    return out


def probe(settings: ZenohSettings) -> str | None:
    """Open and close a session with ``settings``' configuration but no endpoints and no
    scouting (nothing bound or contacted); Zenoh's refusal, cleaned, or None."""
    conf = to_zenoh_config(settings)
    for key, value in (("mode", '"peer"'), ("listen/endpoints", "[]"),
                       ("connect/endpoints", "[]"), ("scouting/multicast/enabled", "false"),
                       ("scouting/gossip/enabled", "false")):
        conf.insert_json5(key, value)
    try:
        zenoh.open(conf).close()
    except zenoh.ZError as exc:
        return clean_zenoh_error(exc)
    return None


def _probe_location(message: str, where: str) -> str:
    low = message.lower()
    if "access control" in low or "acl" in low:
        return f"{where}.access_control"
    if "usrpwd" in low or "user-password" in low:
        return f"{where}.auth"
    if "tls" in low:
        return f"{where}.tls"
    return where


def zenoh_problems(z: ZenohSettings, where: str = "zenoh") -> list[Problem]:
    """Every problem a session opened from ``z`` would hit before it is up, each as
    (key path, what is wrong and what to do); empty when it would open."""
    out: list[Problem] = []
    if z.zenoh_config_file is not None:
        problem = file_problem(z.zenoh_config_file, "native Zenoh config file")
        if problem is not None:
            return [(f"{where}.zenoh_config_file", problem)]
    out += _tls_problems(z, where)
    out += _auth_problems(z, where)
    if out:
        return out  # the probe would only repeat them in Zenoh's words
    try:
        refusal = probe(z)
    except ValueError as exc:  # a value Zenoh refuses, named by its Zenoh key
        return [_refused_value(str(exc), where)]
    if refusal is not None:
        loc = _probe_location(refusal, where)
        out.append((loc, f"Zenoh refuses it: {refusal} (fix the [{loc}] table)"))
    return out


_ZENOH_KEYS = (("access_control", "access_control"), ("transport/link/tls/", "tls."),
               ("transport/auth/usrpwd/", "auth."), ("connect/", "connect"),
               ("listen/", "listen"), ("transport/link/rx/max_message_size",
                                       "max_message_size"))


def _refused_value(message: str, where: str) -> Problem:
    """``zenoh config <zenoh key>: why`` as (our key path, why)."""
    head, _, why = message.partition(": ")
    zkey = head.removeprefix("zenoh config ").strip()
    for prefix, ours in _ZENOH_KEYS:
        if zkey.startswith(prefix):
            rest = zkey[len(prefix):] if ours.endswith(".") else ""
            return f"{where}.{ours}{rest}", f"Zenoh refuses the value: {why}"
    if head.startswith("zenoh config file"):
        return f"{where}.zenoh_config_file", message
    if message.startswith("auth:"):
        return f"{where}.auth", message.removeprefix("auth: ")
    return where, message
