"""Who may steer the vehicle: the ``[commands]`` section and the access control behind it.

Operator commands (``engage``, ``disengage``, ``hold``, ``land`` on
``<prefix>/<vehicle>/command``) are refused, counted and logged unless the config names
who may send them (issue 12 item 11: with the old default any peer that reached the Zenoh
port could arm and take off the vehicle). The companion cannot tell senders apart itself
(a Zenoh sample carries no authenticated identity), so the naming is done by Zenoh's
access control, which drops a put from anyone else before it reaches the companion:

- ``accept = "acl"`` (default): this session's access control decides.

  * With ``[[commands.operators]]`` (each an ACL subject: ``interfaces``,
    ``cert_common_names``, ``usernames``; all the lists a subject gives must match) the
    companion writes that access control itself (:func:`operator_acl`): deny by default;
    anyone may put goal, obstacle and fleet tracks and see our status and fleet state;
    only the operators may put commands. The shipped config names ``interfaces =
    ["lo"]``: processes on the companion computer itself.
  * With a hand-written ``[zenoh.access_control]`` (the secure example) that table must
    deny by default and let only named subjects put on the command key
    (:func:`analyse_acl`); otherwise commands are refused.
  * With neither, every command is refused (``rejected.unauthorized``).

- ``accept = "router"``: a client of a router whose own access control decides (the
  deployment example); the router must be authenticated (``tls/`` or ``quic/``
  endpoints and ``zenoh.tls.root_ca_certificate``), or anyone who can impersonate it
  could steer the vehicle.
- ``accept = "any"``: **unsafe**, an explicit opt-in: anyone who reaches a Zenoh
  endpoint of this companion (or of a peer or router it is connected to) may engage,
  land or disengage it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

import zenoh
from pydantic import Field, model_validator

from apf_mav.companion.sections import Strict
from apf_mav.io.zenoh_settings import ZenohSettings

__all__ = ["CommandAuthority", "CommandsSection", "OperatorSubject", "analyse_acl",
           "command_authority", "commands_problems", "operator_acl"]

Name = Annotated[str, Field(min_length=1, max_length=255, pattern=r"^\S+$")]
_SUBJECT_KEYS = ("interfaces", "cert_common_names", "usernames", "link_protocols", "zids")


class OperatorSubject(Strict):
    """One Zenoh ACL subject allowed to send commands: the network interface the operator's
    session arrives on (``lo``: this computer), its TLS certificate's common name, its
    user-password user name. Every list given must match (a subject with
    ``usernames = ["operator"]`` and ``cert_common_names = ["op.fleet"]`` needs both); give
    two subjects for "either"."""

    interfaces: list[Name] = Field(default_factory=list)
    cert_common_names: list[Name] = Field(default_factory=list)
    usernames: list[Name] = Field(default_factory=list)

    @model_validator(mode="after")
    def _names_someone(self) -> OperatorSubject:
        if not (self.interfaces or self.cert_common_names or self.usernames):
            raise ValueError("an operator must name interfaces, cert_common_names or "
                             "usernames (an empty subject would be anyone)")
        return self


class CommandsSection(Strict):
    """``[commands]``: who may send operator commands (see the module docstring)."""

    accept: Literal["acl", "router", "any"] = "acl"
    operators: list[OperatorSubject] = Field(default_factory=list)


@dataclass(frozen=True, slots=True)
class CommandAuthority:
    """Whether commands are taken, and the one line the status and the logs show:
    who may send them, or why nobody may."""

    policy: str
    accepts: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"accept": self.policy, "accepted": self.accepts, "detail": self.detail}


def operator_acl(prefix: str, vehicle: str, operators: list[OperatorSubject],
                 fleet_subscribe: bool = True) -> dict[str, Any]:
    """The access control the companion writes for ``[[commands.operators]]``: deny by
    default; anyone may put this vehicle's goal, world obstacles and fleet states and
    receive our status and fleet state; only the operators may put commands."""
    base = f"{prefix}/{vehicle}"
    tracks = [f"{base}/goal", f"{prefix}/world/obstacles/**"]
    if fleet_subscribe:
        tracks.append(f"{prefix}/fleet/*/state")
    rule = {"messages": ["put"], "permission": "allow"}
    subjects: list[dict[str, Any]] = [{"id": "apf-mav-anyone"}]
    for i, op in enumerate(operators):
        subjects.append({"id": f"apf-mav-operator-{i}",
                         **{k: v for k, v in op.model_dump().items() if v}})
    return {
        "enabled": True, "default_permission": "deny",
        "rules": [
            {"id": "apf-mav-tracks-in", **rule, "flows": ["ingress"], "key_exprs": tracks},
            {"id": "apf-mav-reports-out", **rule, "flows": ["egress"],
             "key_exprs": [f"{base}/status", f"{prefix}/fleet/{vehicle}/state"]},
            {"id": "apf-mav-subscriptions", "messages": ["declare_subscriber"],
             "permission": "allow", "flows": ["ingress", "egress"],
             "key_exprs": [f"{prefix}/**"]},
            {"id": "apf-mav-commands-in", **rule, "flows": ["ingress"],
             "key_exprs": [f"{base}/command"]}],
        "subjects": subjects,
        "policies": [
            {"rules": ["apf-mav-tracks-in", "apf-mav-reports-out", "apf-mav-subscriptions"],
             "subjects": ["apf-mav-anyone"]},
            {"rules": ["apf-mav-commands-in"],
             "subjects": [s["id"] for s in subjects[1:]]}],
    }


def _includes(pattern: Any, key: str) -> bool:
    try:
        return bool(zenoh.KeyExpr(str(pattern)).includes(zenoh.KeyExpr(key)))
    except zenoh.ZError:
        return False


def _subject_text(subject: dict[str, Any]) -> str:
    parts = "; ".join(f"{k} {', '.join(map(str, subject[k]))}" for k in _SUBJECT_KEYS
                      if subject.get(k))
    sid = str(subject.get("id"))
    return parts if sid.startswith("apf-mav-") else f"'{sid}' ({parts})"


def analyse_acl(acl: dict[str, Any] | None, command_key: str) -> tuple[bool, str]:
    """Whether ``acl`` (Zenoh's ``access_control`` object) lets only named subjects put on
    ``command_key``, and the one line saying who, or why not.

    Named: a subject with at least one of interfaces, cert_common_names, usernames (or
    Zenoh's link_protocols, zids). The ACL must be enabled and deny by default (Zenoh's
    default); deny rules only take permissions away and are not needed here.
    """
    if not acl or not acl.get("enabled"):
        return False, ("no access control names who may send them (name the operators in "
                       "[[commands.operators]], or see docs/companion.md)")
    if acl.get("default_permission", "deny") != "deny":
        return False, ("zenoh.access_control allows by default, so anyone may put on "
                       f"{command_key}: set default_permission = \"deny\"")
    rules = {r.get("id"): r for r in acl.get("rules") or [] if isinstance(r, dict)}
    allowing = {rid for rid, r in rules.items()
                if r.get("permission") == "allow" and "put" in (r.get("messages") or [])
                and "ingress" in (r.get("flows") or [])
                and any(_includes(k, command_key) for k in r.get("key_exprs") or [])}
    subjects = {s.get("id"): s for s in acl.get("subjects") or [] if isinstance(s, dict)}
    named: list[str] = []
    for policy in acl.get("policies") or []:
        if not isinstance(policy, dict) or not allowing & set(policy.get("rules") or []):
            continue
        for sid in policy.get("subjects") or []:
            subject = subjects.get(sid, {})
            if not any(subject.get(k) for k in _SUBJECT_KEYS):
                return False, (f"zenoh.access_control lets subject '{sid}', which names no "
                               f"interface, certificate or user (anyone), put on "
                               f"{command_key}")
            named.append(_subject_text(subject))
    if not named:
        return False, (f"no rule of zenoh.access_control allows put on {command_key} "
                       "(add one for the operator's subject)")
    return True, f"only {' or '.join(sorted(set(named)))}, by Zenoh's access control"


def command_authority(commands: CommandsSection, zenoh_settings: ZenohSettings,
                      command_key: str) -> CommandAuthority:
    """The authority the config establishes (validated configs only)."""
    if commands.accept == "any":
        return CommandAuthority("any", True, "anyone who reaches a Zenoh endpoint "
                                "(commands.accept = \"any\": unsafe)")
    if commands.accept == "router":
        return CommandAuthority("router", True, "whoever the router's access control "
                                f"lets put on {command_key} (router authenticated by TLS)")
    ok, detail = analyse_acl(zenoh_settings.access_control, command_key)
    return CommandAuthority("acl", ok, detail)


def commands_problems(commands: CommandsSection, z: ZenohSettings) -> list[tuple[str, str]]:
    """What makes a ``[commands]`` section unusable with this ``[zenoh]`` table."""
    out: list[tuple[str, str]] = []
    if commands.operators and commands.accept != "acl":
        out.append(("commands.operators", "operators apply with accept = \"acl\" only"))
    if commands.accept == "router":
        if z.mode != "client":
            out.append(("commands.accept", "\"router\" needs zenoh.mode = \"client\" (the "
                        "router's access control decides who may send commands)"))
        plain = [ep for ep in z.connect if not ep.startswith(("tls/", "quic/"))]
        if plain or z.tls is None or z.tls.root_ca_certificate is None \
                or not z.tls.verify_name_on_connect:
            out.append(("commands.accept", "\"router\" needs an authenticated router: "
                        "tls/ (or quic/) connect endpoints, zenoh.tls.root_ca_certificate and "
                        f"verify_name_on_connect (plain: {plain or 'none'})"))
    return out
