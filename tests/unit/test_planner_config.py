"""PlannerConfig: nested sections, named errors, moved keys, presets, one model dispatch."""

from __future__ import annotations

import math
import tomllib

import pytest

from apf_mav.core.forces import GeCui2002, Khatib1986, Yin2009, build_force_model
from apf_mav.core.params import (
    GeCui2002Config,
    Khatib1986Config,
    PlannerConfig,
    PlannerConfigError,
    Yin2009Config,
)
from apf_mav.core.planner import Planner
from apf_mav.core.presets import PRESETS
from apf_mav.paths import data_dir

pytestmark = pytest.mark.unit

def test_defaults_are_the_papers_fig12_and_round_trip() -> None:
    cfg = PlannerConfig()
    assert cfg.model == "yin2009" and cfg.vehicle.mass == 10.0 and cfg.preset is None
    y = cfg.yin2009
    assert (y.alpha_q, y.alpha_v, y.alpha_a, y.eta_1, y.eta_2, y.eta_3, y.rho_0) == (
        3.0, 5.0, 4.0, 12.0, 15.0, 15.0, 4.0)
    assert (y.switch_width_v_m_s, y.switch_width_a_m_s2) == (0.0, 0.0)  # the exact switch
    assert cfg.scheme.acceleration == "implicit"
    assert PlannerConfig.from_mapping(cfg.to_mapping()) == cfg
    assert PlannerConfig.from_mapping({}) == cfg


def test_paper_preset_is_todays_defaults() -> None:
    cfg = PlannerConfig.from_mapping({"preset": "paper_fig12"})
    assert cfg.preset == "paper_fig12"
    assert cfg.to_mapping() == {**PlannerConfig().to_mapping(), "preset": "paper_fig12"}
    assert PlannerConfig.from_mapping(cfg.to_mapping()) == cfg


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_is_complete_for_its_model(name: str) -> None:
    preset = PRESETS[name]
    cfg = PlannerConfig.from_mapping({"preset": name})
    assert cfg.model == preset["model"]
    section = cfg.to_mapping()[cfg.model]
    assert set(preset[cfg.model]) == set(section)  # every key spelled out
    assert {k: section[k] for k in preset[cfg.model]} == dict(preset[cfg.model])


def test_keys_beside_a_preset_override_it_key_by_key() -> None:
    cfg = PlannerConfig.from_mapping({"preset": "bench_tuned_yin2009",
                                      "yin2009": {"rho_0": 6},
                                      "vehicle": {"max_speed_m_s": 4.0}})
    assert cfg.yin2009.rho_0 == 6.0 and cfg.yin2009.alpha_q == 12.0
    assert cfg.vehicle.max_speed_m_s == 4.0 and cfg.vehicle.mass == 10.0


def test_a_preset_for_another_model_is_refused() -> None:
    with pytest.raises(PlannerConfigError, match="preset 'paper_fig12' is for model yin2009"):
        PlannerConfig.from_mapping({"preset": "paper_fig12", "model": "ge_cui2002"})
    with pytest.raises(PlannerConfigError, match=r"planner\.preset must be one of paper_fig12"):
        PlannerConfig.from_mapping({"preset": "fastest"})


@pytest.mark.parametrize(("old", "where"), [
    ("name", "[planner] model"),
    ("alpha_q", "[planner.yin2009] alpha_q"),
    ("rho_0", "[planner.yin2009] rho_0"),
    ("mass", "[planner.vehicle] mass"),
    ("robot_radius_m", "[planner.vehicle] robot_radius_m"),
    ("acceleration_scheme", "[planner.scheme] acceleration"),
    ("implicit_tol_m_s2", "[planner.scheme] tol_m_s2"),
    ("lm_wait_s", "[planner.local_minimum] wait_s"),
    ("khatib_xi", "[planner.khatib1986] xi"),
    ("gecui_a_max", "[planner.ge_cui2002] a_max"),
    ("implicit", "[planner.scheme]"),
])
def test_old_flat_keys_say_where_they_moved(old: str, where: str) -> None:
    with pytest.raises(PlannerConfigError) as info:
        PlannerConfig.from_mapping({old: 1.0})
    assert info.value.problems == [(f"planner.{old}", f"planner.{old} moved to {where}")]


def test_unknown_keys_are_refused_by_name_with_the_known_ones() -> None:
    with pytest.raises(PlannerConfigError, match=r"unknown key planner\.alpha_x; known: model"):
        PlannerConfig.from_mapping({"alpha_x": 1.0})
    with pytest.raises(PlannerConfigError,
                       match=r"unknown key planner\.local_minimum\.bogus; known keys in "
                             r"\[planner\.local_minimum\]: enabled, window_s"):
        PlannerConfig.from_mapping({"local_minimum": {"bogus": 1}})
    with pytest.raises(PlannerConfigError, match=r"planner\.vehicle must be a table"):
        PlannerConfig.from_mapping({"vehicle": 3})


@pytest.mark.parametrize(("table", "path", "words"), [
    ({"vehicle": {"mass": 0.0}}, "planner.vehicle.mass",
     "planner.vehicle.mass = 0.0 is out of range: allowed 0 < value (finite)"),
    ({"yin2009": {"alpha_q": -1.0}}, "planner.yin2009.alpha_q",
     "allowed 1e-12 <= value <= 1e+12"),
    ({"yin2009": {"rho_0": math.inf}}, "planner.yin2009.rho_0", "out of range"),
    ({"yin2009": {"switch_width_a_m_s2": -0.1}}, "planner.yin2009.switch_width_a_m_s2",
     "allowed 0 <= value <= 1e+06"),
    ({"yin2009": {"eta_1": "12"}}, "planner.yin2009.eta_1", "must be a number"),
    ({"scheme": {"max_iter": 0}}, "planner.scheme.max_iter", "allowed 1 <= value <= 10000"),
    ({"scheme": {"max_iter": 2.5}}, "planner.scheme.max_iter", "must be an integer"),
    ({"scheme": {"acceleration": "rk4"}}, "planner.scheme.acceleration",
     "must be one of explicit, implicit"),
    ({"local_minimum": {"enabled": 1}}, "planner.local_minimum.enabled",
     "must be true or false"),
    ({"model": "apf"}, "planner.model", "yin2009, ge_cui2002, khatib1986"),
])
def test_bad_values_name_their_key_path_and_the_allowed_range(table: dict, path: str,
                                                              words: str) -> None:
    with pytest.raises(PlannerConfigError) as info:
        PlannerConfig.from_mapping(table)
    assert [p for p, _ in info.value.problems] == [path]
    assert words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_every_problem_is_listed_at_once() -> None:
    with pytest.raises(PlannerConfigError) as info:
        PlannerConfig.from_mapping({"alpha_q": 1.0, "vehicle": {"mass": -1},
                                    "khatib1986": {"eta": 0.0, "xx": 1}})
    assert sorted(p for p, _ in info.value.problems) == [
        "planner.alpha_q", "planner.khatib1986.eta", "planner.khatib1986.xx",
        "planner.vehicle.mass"]


def test_integers_are_accepted_for_floats() -> None:
    cfg = PlannerConfig.from_mapping({"yin2009": {"alpha_q": 2}, "scheme": {"max_iter": 7}})
    assert cfg.yin2009.alpha_q == 2.0 and isinstance(cfg.yin2009.alpha_q, float)
    assert cfg.scheme.max_iter == 7


def test_the_extremes_of_every_range_build_the_fields_parameters() -> None:
    """A section that passes its checks always builds (the ranges are the field's)."""
    lo = Yin2009Config(alpha_q=1e-12, alpha_v=1e-12, alpha_a=1e-12, i=1e-6, j=1e-6, k=1e-6,
                       eta_1=1e-12, eta_2=1e-12, eta_3=1e-12, rho_0=1e-9)
    hi = Yin2009Config(alpha_q=1e12, alpha_v=1e12, alpha_a=1e12, i=100.0, j=100.0, k=100.0,
                       eta_1=1e12, eta_2=1e12, eta_3=1e12, rho_0=1e9,
                       switch_width_v_m_s=1e6, switch_width_a_m_s2=1e6)
    for y in (lo, hi):
        y.attraction()
        y.repulsion()
    GeCui2002Config(alpha_p=1e12, alpha_v=1e-12, m=100.0, n=1e-6, eta=1e12, rho_0=1e-9,
                    a_max=1e9).params()
    Khatib1986Config(xi=1e-12, eta=1e12, rho_0=1e9).params()


@pytest.mark.parametrize(("model", "cls", "rho"), [
    ("yin2009", Yin2009, 4.0), ("ge_cui2002", GeCui2002, 3.0), ("khatib1986", Khatib1986, 5.0)])
def test_the_model_is_chosen_once_with_its_own_section(model: str, cls: type,
                                                       rho: float) -> None:
    cfg = PlannerConfig.from_mapping({"model": model, "ge_cui2002": {"rho_0": 3.0},
                                      "khatib1986": {"rho_0": 5.0}})
    assert isinstance(build_force_model(cfg), cls)
    assert cfg.influence_range_m == rho == Planner(cfg, 2).influence_range_m


def test_shipped_planner_tables_are_valid_and_nested() -> None:
    """Every shipped [planner] table loads (the old flat keys would be refused)."""
    tables = [tomllib.loads(p.read_text(encoding="utf-8")).get("planner")
              for p in sorted(data_dir().rglob("*.toml"))]
    assert len([t for t in tables if t is not None]) >= 10
    for table in tables:
        if table is not None:
            PlannerConfig.from_mapping(table)
