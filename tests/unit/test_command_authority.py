"""Who may steer the vehicle (issue 12 item 11): commands are refused, counted and shown in
the status unless the config names who may send them; the access control the companion
writes for ``[[commands.operators]]``; a hand-written access control analysed for the
command key; the router and "any" policies and their requirements."""

from __future__ import annotations

import copy
import json
import tomllib
from typing import Any

import pytest

from apf_mav.companion.authority import analyse_acl, operator_acl
from apf_mav.companion.config import ConfigError, config_from_dict
from apf_mav.companion.intake import TrackIntake
from apf_mav.estimation import TrackTable
from apf_mav.estimation.config import EstimationConfig
from apf_mav.paths import config_dir

pytestmark = pytest.mark.unit

KEY = "apf/vehicle1/command"


def cfg(**sections: Any) -> Any:
    return config_from_dict({"vehicle": {"name": "vehicle1"}, **sections}, env={})


def secure_example() -> dict[str, Any]:
    return tomllib.loads((config_dir() / "zenoh-secure-example.toml").read_text())["zenoh"]


def test_without_a_named_operator_every_command_is_refused_and_counted() -> None:
    c = cfg()
    auth = c.command_authority
    assert (auth.policy, auth.accepts) == ("acl", False)
    assert "[[commands.operators]]" in auth.detail
    it = TrackIntake(TrackTable(EstimationConfig()), "apf/vehicle1/goal",
                     "apf/fleet/vehicle1/state", "apf/fleet/", auth)
    assert it.command([(KEY, b"engage", 0.0), (KEY, b'{"command": "land"}', 0.0)]) is None
    assert it.rejected["unauthorized"] == 2 and it.rejected["command"] == 0
    assert auth.as_dict() == {"accept": "acl", "accepted": False, "detail": auth.detail}


def test_operators_become_the_sessions_access_control() -> None:
    c = cfg(commands={"operators": [{"interfaces": ["lo"]},
                                    {"usernames": ["op"], "cert_common_names": ["op.x"]}]})
    acl = c.zenoh.access_control
    assert acl == operator_acl("apf", "vehicle1", c.commands.operators)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["apf-mav-commands-in"]["key_exprs"] == [KEY]
    assert rules["apf-mav-tracks-in"]["key_exprs"] == [
        "apf/vehicle1/goal", "apf/world/obstacles/**", "apf/fleet/*/state"]
    assert rules["apf-mav-reports-out"]["flows"] == ["egress"]
    policies = {tuple(p["rules"]): p["subjects"] for p in acl["policies"]}
    assert policies[("apf-mav-commands-in",)] == ["apf-mav-operator-0", "apf-mav-operator-1"]
    assert {"id": "apf-mav-operator-1", "cert_common_names": ["op.x"],
            "usernames": ["op"]} in acl["subjects"]
    auth = c.command_authority
    assert auth.accepts and auth.detail == (
        "only cert_common_names op.x; usernames op or interfaces lo, by Zenoh's access "
        "control")
    it = TrackIntake(TrackTable(EstimationConfig()), "apf/vehicle1/goal",
                     "apf/fleet/vehicle1/state", "apf/fleet/", auth)
    assert it.command([(KEY, b"engage", 0.0)]) == "engage"


def test_the_secure_examples_own_access_control_names_the_operator_only() -> None:
    ok, detail = analyse_acl(secure_example()["access_control"], KEY)
    assert ok and detail == "only 'operator' (usernames operator), by Zenoh's access control"
    # its perception rule is by user name OR certificate name (two subjects)
    subjects = {s["id"]: s for s in secure_example()["access_control"]["subjects"]}
    assert subjects["perception-user"] == {"id": "perception-user", "usernames": ["perception"]}
    assert set(subjects["perception-cert"]) == {"id", "cert_common_names"}


@pytest.mark.parametrize(("change", "words"), [
    (lambda a: a.update(enabled=False), "no access control names"),
    (lambda a: a.update(default_permission="allow"), "allows by default"),
    (lambda a: a["subjects"].append({"id": "all"}) or a["policies"].append(
        {"rules": ["goal-and-commands"], "subjects": ["all"]}), "names no interface"),
    (lambda a: a["rules"][1].update(key_exprs=["apf/vehicle1/goal"]), "no rule of"),
    (lambda a: a["rules"][1].update(flows=["egress"]), "no rule of"),
    (lambda a: a["rules"][1].update(permission="deny"), "no rule of"),
])
def test_a_hand_written_acl_that_does_not_name_the_operator_refuses_commands(
        change: Any, words: str) -> None:
    acl = copy.deepcopy(secure_example()["access_control"])
    change(acl)
    ok, detail = analyse_acl(acl, KEY)
    assert not ok and words in detail


def test_a_wildcard_rule_covers_the_command_key() -> None:
    acl = copy.deepcopy(secure_example()["access_control"])
    acl["rules"][1]["key_exprs"] = ["apf/*/command"]
    assert analyse_acl(acl, KEY)[0]
    acl["rules"][1]["key_exprs"] = ["apf/**"]
    assert analyse_acl(acl, KEY)[0]


def test_any_is_an_explicit_unsafe_opt_in() -> None:
    auth = cfg(commands={"accept": "any"}).command_authority
    assert auth.accepts and "unsafe" in auth.detail


ROUTER_ZENOH = {"mode": "client", "connect": ["tls/router.fleet.example:7447"],
                "tls": {"root_ca_certificate": "/etc/ca.pem"}}


def test_router_needs_an_authenticated_router() -> None:
    assert cfg(commands={"accept": "router"}, zenoh=ROUTER_ZENOH).command_authority.accepts
    for zenoh, words in (
            ({"mode": "peer"}, 'needs zenoh.mode = "client"'),
            ({**ROUTER_ZENOH, "connect": ["tcp/10.0.0.1:7447"]}, "authenticated router"),
            ({**ROUTER_ZENOH, "tls": None}, "root_ca_certificate"),
            ({**ROUTER_ZENOH, "tls": {"root_ca_certificate": "/etc/ca.pem",
                                      "verify_name_on_connect": False}}, "verify_name")):
        with pytest.raises(ConfigError) as err:
            cfg(commands={"accept": "router"}, zenoh={k: v for k, v in zenoh.items()
                                                       if v is not None})
        loc, msg = err.value.problems[0]
        assert loc == "commands.accept" and words in msg, err.value.problems


@pytest.mark.parametrize(("commands", "zenoh", "loc", "words"), [
    ({"operators": [{}]}, {}, "commands.operators.0", "an empty subject would be anyone"),
    ({"operators": [{"usernames": [""]}]}, {}, "commands.operators.0.usernames.0",
     "at least 1 character"),
    ({"operators": [{"interfaces": ["lo"]}]},
     {"access_control": {"enabled": True}}, "commands.operators", "not both"),
    ({"accept": "any", "operators": [{"interfaces": ["lo"]}]}, {}, "commands.operators",
     'accept = "acl" only'),
    ({"accept": "everyone"}, {}, "commands.accept", "'acl', 'router' or 'any'"),
])
def test_bad_commands_sections_name_the_key(commands: dict[str, Any], zenoh: dict[str, Any],
                                            loc: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        cfg(commands=commands, zenoh=zenoh)
    assert any(p[0] == loc and words in p[1] for p in err.value.problems), err.value.problems


def test_the_status_says_who_may_send_commands() -> None:
    from apf_mav.companion.status import StatusInputs, status_message

    auth = cfg().command_authority
    s = StatusInputs(vehicle="v", stamp_s=1.0, state="READY", state_since_s=1.0,
                     failsafe_reason=None, mode=None, armed=False, target_rate_hz=20.0,
                     measured_rate_hz=0.0, ticks=1, overruns=0, skipped=0, goal_tracks=0,
                     obstacle_tracks=0, fleet_tracks=0, rejected={"unauthorized": 3},
                     estimation={}, goal_age_s=None, distance_to_goal_m=None,
                     min_clearance_m=None, setpoints_sent=0, position_ned_m=None,
                     velocity_ned_m_s=None, planner_mode=None, commands=auth.as_dict())
    body = json.loads(status_message(s))
    assert body["commands"]["accepted"] is False and body["rejected"]["unauthorized"] == 3
