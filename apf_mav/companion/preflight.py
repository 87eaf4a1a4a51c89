"""The resource half of validating a companion config: what ``apf-mav run`` would stumble
on at start-up, found before anything is opened (issue 12 item 5: ``config check``
passed files that ``run`` then crashed on).

:func:`companion_problems` is called by :func:`load_config` (here),
which both ``apf-mav run`` and ``apf-mav config check`` use: one code path. It checks

- ``[mavlink]``: the signing key (file: exists, a regular file, mode 0600, 32 raw bytes
  or 64 hex digits; or the environment variable), a serial device that exists;
- ``[zenoh]``: :func:`apf_mav.io.zenoh_preflight.zenoh_problems` (TLS files, the
  user-password dictionary and password variable, Zenoh's own checks on a probe
  session with no endpoints);
- ``[commands]``: a native Zenoh config file's access control is not read for the
  command authority; with ``operators`` it would be replaced, so it is refused.

What cannot be known before the daemon runs (a port taken by then, a router that is
down, an autopilot that never answers) stays a runtime failure: exit 1, not 2.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import zenoh

from apf_mav.companion.config import CompanionConfig, ConfigError, config_from_dict, read_toml
from apf_mav.io.mavlink import LinkSettings
from apf_mav.io.mavlink.signing import SigningKeyError, load_key_env, load_key_file
from apf_mav.io.zenoh_preflight import zenoh_problems

__all__ = ["companion_problems", "link_problems"]

Problem = tuple[str, str]


def link_problems(m: LinkSettings, where: str = "mavlink") -> list[Problem]:
    """What the MAVLink link would refuse when it opens (the process environment is the
    one the daemon runs with)."""
    out: list[Problem] = []
    try:
        if m.signing_key_file is not None:
            load_key_file(Path(m.signing_key_file))
        elif m.signing_key_env is not None:
            load_key_env(m.signing_key_env)
    except SigningKeyError as exc:
        key = "signing_key_file" if m.signing_key_file is not None else "signing_key_env"
        out.append((f"{where}.{key}", str(exc)))
    conn = m.connection
    if conn.scheme == "serial" and not os.path.exists(conn.host):
        out.append((f"{where}.url", f"serial device {conn.host} does not exist (is the "
                    "autopilot's cable plugged in? e.g. /dev/ttyACM0 for USB, /dev/ttyAMA0 "
                    "for a Raspberry Pi UART)"))
    return out


def _native_acl_enabled(cfg: CompanionConfig) -> bool:
    path = cfg.zenoh.zenoh_config_file
    if path is None:
        return False
    try:
        acl = json.loads(zenoh.Config.from_file(str(path)).get_json("access_control"))
    except (zenoh.ZError, ValueError):
        return False  # the Zenoh checks report the file itself
    return bool(isinstance(acl, dict) and acl.get("enabled"))


def companion_problems(cfg: CompanionConfig) -> list[Problem]:
    """Every problem ``apf-mav run`` would hit before its loop starts; empty when none."""
    out = link_problems(cfg.mavlink)
    out += zenoh_problems(cfg.zenoh)
    if _native_acl_enabled(cfg) and cfg.commands.operators:
        out.append(("commands.operators", f"the native Zenoh config file "
                    f"{cfg.zenoh.zenoh_config_file} has its own access_control, which the "
                    "operators' access control would replace: move its rules into "
                    "[zenoh.access_control] instead of naming operators"))
    return out


def load_config(path: str | Path, env: dict[str, str] | None = None, *,
                resources: bool = True) -> CompanionConfig:
    """Read and validate a companion TOML file, exactly as ``apf-mav run`` does.

    The keys and values (:func:`config_from_dict`), then, with ``resources``, everything
    the daemon would otherwise stumble on at start-up
    (:func:`apf_mav.companion.preflight.companion_problems`): the files, devices and
    environment variables it names, and Zenoh's own checks. ``apf-mav config check``
    calls this very function, so a file that passes the check runs.
    """
    cfg = config_from_dict(read_toml(path), str(path), env)
    if resources:
        problems = companion_problems(cfg)
        if problems:
            raise ConfigError(str(path), problems)
    return cfg
