"""A Zenoh router for a fleet: ``apf-mav router --config FILE``.

Zenoh peers exchange data with the peers they are connected to; two peers that share only
a third peer do not hear each other through it (a peer does not forward for others). A
fleet therefore either connects every peer to every other (the demo's default on one
machine) or makes every process a *client* of a *router*, which forwards between all its
clients and to other routers (site to site). zenoh-python opens a router with
``mode = "router"`` in the session's config, so the router is this small process, with
the very settings the companion's ``[zenoh]`` table takes (listen/connect endpoints, TLS
and mutual TLS, user-password authentication with a ``dictionary_file``, Zenoh's access
control), through the same :func:`apf_mav.io.zenoh_io.to_zenoh_config`.

The file (``apf-mav config show router``)::

    [router]                    # marks a router config (apf-mav config check knows it)
    name = "site-router"        # for the logs
    [zenoh]                     # apf_mav.io.zenoh_io.ZenohSettings; mode is "router"
    listen = ["tcp/0.0.0.0:7447"]
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from apf_mav.companion.config import ConfigError, bool_problems, interpolate_env, read_toml
from apf_mav.io.zenoh_io import ZenohSettings, open_session
from apf_mav.io.zenoh_preflight import zenoh_problems

log = logging.getLogger(__name__)


class RouterConfigError(ValueError):
    """A router file that cannot be used. ``problems`` lists ``(key.path, message)``."""

    def __init__(self, source: str, problems: list[tuple[str, str]]) -> None:
        self.source = source
        self.problems = problems
        lines = "\n".join(f"  {loc}: {msg}" for loc, msg in problems)
        super().__init__(f"{source}: invalid router config:\n{lines}")


class RouterSection(BaseModel):
    """``[router]``: what the router calls itself in its logs."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=64)] = "apf-mav-router"


class RouterConfig(BaseModel):
    """A router config: ``[router]`` and ``[zenoh]`` (``mode`` defaults to, and must be,
    ``"router"``; at least one ``listen`` endpoint, or nobody can connect)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    router: RouterSection
    zenoh: ZenohSettings

    @field_validator("zenoh", mode="before")
    @classmethod
    def _router_mode(cls, value: Any) -> Any:
        if isinstance(value, dict):
            value = {"mode": "router", **value}
        return value

    @field_validator("zenoh")
    @classmethod
    def _listens(cls, value: ZenohSettings) -> ZenohSettings:
        if value.mode != "router":
            raise ValueError(f"mode: a router config has mode = \"router\", got "
                             f"{value.mode!r}")
        if not value.listen:
            raise ValueError("listen: a router needs at least one listen endpoint "
                             "(e.g. tcp/0.0.0.0:7447 or tls/0.0.0.0:7447)")
        return value


def is_router_config(data: dict[str, Any]) -> bool:
    """A parsed TOML file with a ``[router]`` table is a router config."""
    return isinstance(data.get("router"), dict)


def router_config_from_dict(data: dict[str, Any], source: str = "<router config>",
                            env: dict[str, str] | None = None) -> RouterConfig:
    """Validate a parsed router file (``${NAME}`` environment references first).

    Raises
    ------
    RouterConfigError
        Every problem, each with its dotted key path.
    """
    data, problems = interpolate_env(data, env)
    problems += bool_problems(RouterConfig, data)
    try:
        cfg = RouterConfig.model_validate(data)
    except ValidationError as exc:
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
            msg = ("unknown key (not allowed here; check the spelling)"
                   if err["type"] == "extra_forbidden"
                   else err["msg"].removeprefix("Value error, "))
            problems.append((loc, msg))
        raise RouterConfigError(source, problems) from None
    if problems:
        raise RouterConfigError(source, problems)
    return cfg


def load_router_config(path: str | Path, env: dict[str, str] | None = None, *,
                       resources: bool = True) -> RouterConfig:
    """Read and validate a router TOML file (see :func:`router_config_from_dict`), then,
    with ``resources``, what the router would stumble on when it opens
    (:func:`apf_mav.io.zenoh_preflight.zenoh_problems`): ``apf-mav router`` and ``apf-mav
    config check`` both call this."""
    try:
        data = read_toml(path, "router config")
    except ConfigError as exc:
        raise RouterConfigError(exc.source, exc.problems) from None
    cfg = router_config_from_dict(data, str(path), env)
    if resources:
        problems = zenoh_problems(cfg.zenoh)
        if problems:
            raise RouterConfigError(str(path), problems)
    return cfg


def summary_lines(cfg: RouterConfig) -> list[str]:
    """What ``apf-mav config check`` prints for a router file."""
    z = cfg.zenoh
    acl = z.access_control or {}
    security = [name for name, on in (
        ("TLS" + (" (mutual)" if z.tls and z.tls.enable_mtls else ""), z.tls is not None),
        ("user-password", z.auth is not None),
        (f"access control (default {acl.get('default_permission', 'allow')}, "
         f"{len(acl.get('rules', []))} rules)", bool(acl.get("enabled")))) if on]
    return [
        f"router    {cfg.router.name}: listen {z.listen}, connect {z.connect}, "
        f"multicast scouting {'on' if z.multicast_scouting else 'off'}",
        f"security  {', '.join(security) or 'none (plain tcp, anyone may connect)'}",
    ]


def run_router(cfg: RouterConfig, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> int:
    """Open the router session, call ``on_ready()`` once it listens, serve until ``stop``
    is set, close. Returns 0; :class:`ConnectionError` when Zenoh cannot open it."""
    with open_session(cfg.zenoh) as session:
        log.info("router %s (zid %s) listening on %s%s", cfg.router.name, session.zid(),
                 ", ".join(cfg.zenoh.listen),
                 f", connected to {', '.join(cfg.zenoh.connect)}" if cfg.zenoh.connect
                 else "")
        if on_ready is not None:
            on_ready()
        stop.wait()
        log.info("router %s stopping", cfg.router.name)
    return 0
