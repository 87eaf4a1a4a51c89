"""Planner configuration: one frozen dataclass per TOML section, range-checked.

Built from a scenario's ``[planner]`` table or the companion's with
:meth:`PlannerConfig.from_mapping`. Every key is optional; the defaults are the paper's
Fig. 12 parameters (Yin et al. 2009; the preset ``paper_fig12``). Unknown keys are refused
by name, the flat keys of earlier versions with where each one moved, and a value out of
range with its key path and the allowed range (:class:`PlannerConfigError`)::

    [planner]
    model = "yin2009"            # yin2009 | ge_cui2002 | khatib1986 (the force model)
    preset = "paper_fig12"       # optional, apf_mav.core.presets; keys below override it

    [planner.vehicle]
    mass = 10.0                  # m_r, eq. (5): acceleration = force / mass
    robot_radius_m = 0.7         # R_rob (a scenario takes it from [robot] radius_m)
    max_speed_m_s = 5.0          # |v_cmd| limit
    max_accel_m_s2 = 3.0         # |acc_cmd| limit

    [planner.yin2009]            # eqs. (8), (16)-(18), (19)-(33)
    alpha_q = 3.0                # attraction gains and exponents
    alpha_v = 5.0
    alpha_a = 4.0
    i = 2.0
    j = 2.0
    k = 2.0
    eta_1 = 12.0                 # repulsion gains
    eta_2 = 15.0
    eta_3 = 15.0
    rho_0 = 4.0                  # influence distance, m (surface to surface)
    switch_width_v_m_s = 0.0     # smooth (19)'s on/off switch at v_ro = 0; 0 = the paper's
    switch_width_a_m_s2 = 0.0    # smooth (19)'s case switch at a_ro = 0; 0 = the paper's

    [planner.ge_cui2002]         # velocity potential (10), braking-distance repulsion
    alpha_p = 2.0
    alpha_v = 4.0
    m = 2.0                      # position exponent
    n = 2.0                      # velocity exponent
    eta = 12.0
    rho_0 = 4.0
    a_max = 3.0                  # braking deceleration in rho_m = v_ro^2 / (2 a_max)

    [planner.khatib1986]         # eqs. (1)-(4)
    xi = 1.0
    eta = 10.0
    rho_0 = 4.0

    [planner.scheme]
    acceleration = "implicit"    # "explicit": a = F_last / m (eq. 5, Fig. 1);
                                 # "implicit": solve m a = F(a) within the tick
    tol_m_s2 = 1e-9              # residual |a - F(a)/m| accepted as converged
    max_iter = 50
    goal_accel_feedforward = false   # add F_ff = m a_g (every model): no lag behind an
                                 # accelerating goal; off = the paper's field

    [planner.local_minimum]      # section 2.4, see apf_mav.core.local_minimum
    enabled = true
    window_s = 3.0               # no progress over this long ...
    progress_m = 0.5             # ... (goal distance fell by less than this) is a trap
    goal_radius_m = 1.0          # within this of the goal nothing is a trap
    wait_s = 3.0                 # then keep following the field this long (waiting)
    standoff_m = 1.0             # escape: detour point this far outside robot + obstacle
    escape_timeout_s = 30.0      # give up an escape after this long, back to the field

    [planner.goal_scaling]       # GNRON-free repulsion (every model), see
    enabled = false              # apf_mav.core.goal_scaling and apf_mav.core.reach_config
    distance_m = 2.0
    exponent = 2.0
    velocity_time_s = 1.0

    [planner.subgoal]            # traps and walls: a bounded visibility-graph search whose
    enabled = false              # path the field tracks (apf_mav.core.subgoal; keys in
                                 # apf_mav.core.reach_config)

    [planner.safety]             # the safety filter on every model's command (on by default;
    mode = "cbf"                 # "off" only to reproduce the paper): keys and meanings in
                                 # apf_mav.core.safety_config, derivation in docs/safety.md
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from apf_mav.core import presets
from apf_mav.core.baselines import GeCuiParams, KhatibParams
from apf_mav.core.config_base import NONNEG as _NONNEG
from apf_mav.core.config_base import POS as _POS
from apf_mav.core.config_base import PlannerConfigError
from apf_mav.core.config_base import Section as _Section
from apf_mav.core.config_base import num as _num
from apf_mav.core.field import AttractionParams
from apf_mav.core.numerics import DISTANCE_RANGE, EXPONENT_RANGE, GAIN_RANGE
from apf_mav.core.reach_config import GoalScalingConfig, SubgoalConfig
from apf_mav.core.repulsion import SWITCH_WIDTH_RANGE, RepulsionParams
from apf_mav.core.safety_config import SafetyConfig, SafetyConfigError

MODELS = ("yin2009", "ge_cui2002", "khatib1986")
SCHEMES = ("explicit", "implicit")


@dataclass(frozen=True, slots=True)
class VehicleConfig(_Section):
    """``[planner.vehicle]``: the virtual mass (eq. 5), the robot's radius and limits."""

    SECTION: ClassVar[str] = "vehicle"
    mass: float = _num(10.0, _POS)
    robot_radius_m: float = _num(0.7, _NONNEG)
    max_speed_m_s: float = _num(5.0, _POS)
    max_accel_m_s2: float = _num(3.0, _POS)


@dataclass(frozen=True, slots=True)
class Yin2009Config(_Section):
    """``[planner.yin2009]``: eqs. (8) and (19) of Yin et al. 2009 and the switch widths."""

    SECTION: ClassVar[str] = "yin2009"
    alpha_q: float = _num(3.0, GAIN_RANGE)
    alpha_v: float = _num(5.0, GAIN_RANGE)
    alpha_a: float = _num(4.0, GAIN_RANGE)
    i: float = _num(2.0, EXPONENT_RANGE)
    j: float = _num(2.0, EXPONENT_RANGE)
    k: float = _num(2.0, EXPONENT_RANGE)
    eta_1: float = _num(12.0, GAIN_RANGE)
    eta_2: float = _num(15.0, GAIN_RANGE)
    eta_3: float = _num(15.0, GAIN_RANGE)
    rho_0: float = _num(4.0, DISTANCE_RANGE)
    switch_width_v_m_s: float = _num(0.0, SWITCH_WIDTH_RANGE)
    switch_width_a_m_s2: float = _num(0.0, SWITCH_WIDTH_RANGE)

    def attraction(self) -> AttractionParams:
        return AttractionParams(self.alpha_q, self.alpha_v, self.alpha_a, self.i, self.j,
                                self.k)

    def repulsion(self) -> RepulsionParams:
        return RepulsionParams(self.eta_1, self.eta_2, self.eta_3, self.rho_0,
                               switch_width_v_m_s=self.switch_width_v_m_s,
                               switch_width_a_m_s2=self.switch_width_a_m_s2)


@dataclass(frozen=True, slots=True)
class GeCui2002Config(_Section):
    """``[planner.ge_cui2002]``: Ge & Cui 2002 (``apf_mav.core.baselines``)."""

    SECTION: ClassVar[str] = "ge_cui2002"
    alpha_p: float = _num(2.0, GAIN_RANGE)
    alpha_v: float = _num(4.0, GAIN_RANGE)
    m: float = _num(2.0, EXPONENT_RANGE)
    n: float = _num(2.0, EXPONENT_RANGE)
    eta: float = _num(12.0, GAIN_RANGE)
    rho_0: float = _num(4.0, DISTANCE_RANGE)
    a_max: float = _num(3.0, DISTANCE_RANGE)

    def params(self) -> GeCuiParams:
        return GeCuiParams(alpha_p=self.alpha_p, alpha_v=self.alpha_v, m=self.m, n=self.n,
                           eta=self.eta, rho_0=self.rho_0, a_max=self.a_max)


@dataclass(frozen=True, slots=True)
class Khatib1986Config(_Section):
    """``[planner.khatib1986]``: Khatib 1986, eqs. (1)-(4)."""

    SECTION: ClassVar[str] = "khatib1986"
    xi: float = _num(1.0, GAIN_RANGE)
    eta: float = _num(10.0, GAIN_RANGE)
    rho_0: float = _num(4.0, DISTANCE_RANGE)

    def params(self) -> KhatibParams:
        return KhatibParams(xi=self.xi, eta=self.eta, rho_0=self.rho_0)


@dataclass(frozen=True, slots=True)
class SchemeConfig(_Section):
    """``[planner.scheme]``: which robot acceleration the field sees (see the planner)."""

    SECTION: ClassVar[str] = "scheme"
    acceleration: str = field(default="implicit", metadata={"choices": SCHEMES})
    tol_m_s2: float = _num(1e-9, _POS)
    max_iter: int = _num(50, (1, 10_000))
    goal_accel_feedforward: bool = False


@dataclass(frozen=True, slots=True)
class LocalMinimumConfig(_Section):
    """``[planner.local_minimum]``: the section 2.4 monitor (``apf_mav.core.local_minimum``)."""

    SECTION: ClassVar[str] = "local_minimum"
    enabled: bool = True
    window_s: float = _num(3.0, _POS)
    progress_m: float = _num(0.5, _NONNEG)
    goal_radius_m: float = _num(1.0, _NONNEG)
    wait_s: float = _num(3.0, _NONNEG)
    standoff_m: float = _num(1.0, _NONNEG)
    escape_timeout_s: float = _num(30.0, _POS)


_SECTIONS: dict[str, type[_Section]] = {
    c.SECTION: c for c in (VehicleConfig, Yin2009Config, GeCui2002Config, Khatib1986Config,
                           SchemeConfig, LocalMinimumConfig, GoalScalingConfig,
                           SubgoalConfig)}

# old flat key -> (section, key): prefixes of the flat layout, then the renamed ones
_OLD_PREFIX = {"lm_": "local_minimum", "khatib_": "khatib1986", "gecui_": "ge_cui2002",
               "implicit_": "scheme"}
_MOVED: dict[str, tuple[str, str]] = {
    "name": ("", "model"), "acceleration_scheme": ("scheme", "acceleration"),
    **{k: ("vehicle", k) for k in ("mass", "robot_radius_m", "max_speed_m_s",
                                   "max_accel_m_s2")},
    **{k: ("yin2009", k) for k in ("alpha_q", "alpha_v", "alpha_a", "i", "j", "k", "eta_1",
                                   "eta_2", "eta_3", "rho_0")},
    **{pre + f.name: (sec, f.name) for pre, sec in _OLD_PREFIX.items()
       for f in fields(_SECTIONS[sec])},  # type: ignore[arg-type]
}


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Every planner setting: the force model, the preset it came from, the sections.

    Units are SI (m, s; the paper's mass is unitless: force / mass is an acceleration in
    m/s^2). See the module docstring for the TOML keys and their defaults.
    """

    model: str = "yin2009"
    preset: str | None = None
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    yin2009: Yin2009Config = field(default_factory=Yin2009Config)
    ge_cui2002: GeCui2002Config = field(default_factory=GeCui2002Config)
    khatib1986: Khatib1986Config = field(default_factory=Khatib1986Config)
    scheme: SchemeConfig = field(default_factory=SchemeConfig)
    local_minimum: LocalMinimumConfig = field(default_factory=LocalMinimumConfig)
    goal_scaling: GoalScalingConfig = field(default_factory=GoalScalingConfig)
    subgoal: SubgoalConfig = field(default_factory=SubgoalConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    @property
    def model_section(self) -> Yin2009Config | GeCui2002Config | Khatib1986Config:
        """The section of the selected force model (the one place ``model`` is read)."""
        match self.model:
            case "ge_cui2002":
                return self.ge_cui2002
            case "khatib1986":
                return self.khatib1986
            case _:
                return self.yin2009

    @property
    def influence_range_m(self) -> float:
        """rho_0 of the selected force model, m (surface to surface)."""
        return self.model_section.rho_0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise PlannerConfigError([("planner.model", f"planner.model must be one of "
                                       f"{', '.join(MODELS)}; got {self.model!r}")])
        if self.preset is not None and self.preset not in presets.PRESETS:
            raise PlannerConfigError([("planner.preset", f"planner.preset must be one of "
                                       f"{', '.join(presets.PRESETS)}; got {self.preset!r}")])
        s, brake = self.safety, (1.0 - self.safety.control_margin) * self.vehicle.max_accel_m_s2
        if s.mode == "cbf" and not s.obstacle_accel_bound_m_s2 < brake:
            path = "planner.safety.obstacle_accel_bound_m_s2"
            raise PlannerConfigError([(path, f"{path} = {s.obstacle_accel_bound_m_s2} must be "
                                       f"below (1 - planner.safety.control_margin) * "
                                       f"planner.vehicle.max_accel_m_s2 = {brake:g}: the "
                                       "robot must out-brake every obstacle")])

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> PlannerConfig:
        """Build from a ``[planner]`` table (nested sections), over its preset if named.

        Integers are accepted for floats. Raises :class:`PlannerConfigError` (a
        ``ValueError``) listing every unknown or moved key and every bad value found.
        """
        problems: list[tuple[str, str]] = []
        table = _with_preset(data, problems)
        top: dict[str, Any] = {}
        for key, value in table.items():
            if key in ("model", "preset"):
                top[key] = value
            elif key == "safety" and isinstance(value, Mapping):
                try:
                    top[key] = SafetyConfig.from_mapping(value)
                except SafetyConfigError as exc:
                    problems.append((exc.key_path, str(exc)))
            elif key == "safety":
                problems.append(("planner.safety", "planner.safety must be a table "
                                 f"([planner.safety]); got {value!r}"))
            elif key in _SECTIONS and isinstance(value, Mapping):
                top[key] = _section(_SECTIONS[key], value, problems)
            elif key in _SECTIONS:
                problems.append((f"planner.{key}", f"planner.{key} must be a table "
                                 f"([planner.{key}]); got {value!r}"))
            else:
                problems.append(_unknown_top(str(key)))
        if problems:
            raise PlannerConfigError(problems)
        return cls(**top)

    def to_mapping(self) -> dict[str, Any]:
        """The nested table (round-trips through :meth:`from_mapping`)."""
        out: dict[str, Any] = {"model": self.model}
        if self.preset is not None:
            out["preset"] = self.preset
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: getattr(sec, f.name) for f in fields(sec)}
        out["safety"] = self.safety.to_mapping()
        return out


def _with_preset(data: Mapping[str, Any], problems: list[tuple[str, str]]) -> dict[str, Any]:
    """``data`` over the named preset: its sections merged key by key."""
    name = data.get("preset")
    if name is None:
        return dict(data)
    if name not in presets.PRESETS:
        problems.append(("planner.preset", f"planner.preset must be one of "
                         f"{', '.join(presets.PRESETS)}; got {name!r}"))
        return {k: v for k, v in data.items() if k != "preset"}
    base = presets.PRESETS[name]
    if "model" in data and data["model"] != base["model"]:
        problems.append(("planner.model", f"planner.preset {name!r} is for model "
                         f"{base['model']}, but planner.model = {data['model']!r}"))
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v)
                           for k, v in base.items()}
    for key, value in data.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def _section(cls: type[_Section], values: Mapping[str, Any],
             problems: list[tuple[str, str]]) -> _Section | None:
    known = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        path = f"planner.{cls.SECTION}.{key}"
        if key not in known:
            problems.append((path, f"unknown key {path}; known keys in "
                             f"[planner.{cls.SECTION}]: {', '.join(known)}"))
            continue
        default = next(f.default for f in fields(cls) if f.name == key)  # type: ignore[arg-type]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except PlannerConfigError as exc:
        problems.extend(exc.problems)
        return None


def _unknown_top(key: str) -> tuple[str, str]:
    path = f"planner.{key}"
    if key in _MOVED:
        section, new = _MOVED[key]
        where = f"[planner.{section}] {new}" if section else f"[planner] {new}"
        return path, f"{path} moved to {where}"
    if key == "implicit":
        return path, f"{path} moved to [planner.scheme]"
    known = ["model", "preset", *(f"[planner.{s}]" for s in _SECTIONS), "[planner.safety]"]
    return path, f"unknown key {path}; known: {', '.join(known)}"
