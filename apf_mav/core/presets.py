"""Named planner settings a user can pick with ``[planner] preset = "<name>"``.

A preset is a partial ``[planner]`` table: its model and that model's whole section, plus
the virtual mass the gains were chosen for (the field's acceleration is force / mass, so
the gains mean nothing without it). Keys the user writes beside ``preset`` override the
preset's, key by key. Each preset spells out every key of its section, so a later change
of the defaults does not change what a preset means.

``paper_fig12``
    The paper's Fig. 12 gains (Yin, Yin & Lin 2009, section 3: ``alpha = (3, 5, 4)``,
    ``eta = (12, 15, 15)``, ``rho_0 = 4`` m, ``i = j = k = 2``, ``m_r = 10``) with the
    paper's exact switch, and none of the reach options (no goal-acceleration feed-forward,
    no goal scaling, no subgoal search), whatever the defaults. Today's defaults.
``bench_tuned_yin2009``, ``bench_tuned_ge_cui2002``, ``bench_tuned_khatib1986``
    The winners of ``apf-mav bench --tune`` (``apf_mav.bench.tune``: a two-round grid over
    each model's attraction and repulsion gains and its influence range, on the tuning
    suite seed 1001, 32 scenarios, disjoint from the evaluation suite; best success, then
    fewest collisions, then fastest capture), for a vehicle with mass 10, speed limit
    4 m/s, acceleration limit 4 m/s^2 and radius 0.5 m. On the tuning suite: yin2009
    success 0.69, collisions 0.06 (the Fig. 12 gains with attraction x4, repulsion x4,
    rho_0 5 m); ge_cui2002 0.88 / 0.12 (x4, x2, 3 m); khatib1986 0.00 / 0.12 (xi x0.25,
    eta x8, 5 m: no setting captures, the field has no damping).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

_MASS = {"mass": 10.0}

PRESETS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "paper_fig12": {
        "model": "yin2009", "vehicle": _MASS,
        "yin2009": {"alpha_q": 3.0, "alpha_v": 5.0, "alpha_a": 4.0,
                    "i": 2.0, "j": 2.0, "k": 2.0,
                    "eta_1": 12.0, "eta_2": 15.0, "eta_3": 15.0, "rho_0": 4.0,
                    "switch_width_v_m_s": 0.0, "switch_width_a_m_s2": 0.0},
        # the paper's field: none of issue 10's additions, whatever the defaults become
        "scheme": {"goal_accel_feedforward": False},
        "goal_scaling": {"enabled": False}, "subgoal": {"enabled": False},
    },
    # the Fig. 12 gains scaled x4 (attraction), x4 (repulsion); rho_0 5
    "bench_tuned_yin2009": {
        "model": "yin2009", "vehicle": _MASS,
        "yin2009": {"alpha_q": 12.0, "alpha_v": 20.0, "alpha_a": 16.0,
                    "i": 2.0, "j": 2.0, "k": 2.0,
                    "eta_1": 48.0, "eta_2": 60.0, "eta_3": 60.0, "rho_0": 5.0,
                    "switch_width_v_m_s": 0.0, "switch_width_a_m_s2": 0.0},
    },
    # the defaults (2, 4; 12; rho_0 4) scaled x4, x2; rho_0 3
    "bench_tuned_ge_cui2002": {
        "model": "ge_cui2002", "vehicle": _MASS,
        "ge_cui2002": {"alpha_p": 8.0, "alpha_v": 16.0, "m": 2.0, "n": 2.0, "eta": 24.0,
                       "rho_0": 3.0, "a_max": 3.0},
    },
    # the defaults (1; 10; rho_0 4) scaled x0.25, x8; rho_0 5
    "bench_tuned_khatib1986": {
        "model": "khatib1986", "vehicle": _MASS,
        "khatib1986": {"xi": 0.25, "eta": 80.0, "rho_0": 5.0},
    },
})
