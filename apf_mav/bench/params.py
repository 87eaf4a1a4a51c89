"""The planner settings the benchmark runs, chosen by the tuning search (see ``tune.py``).

Every planner gets the same vehicle: mass 10 (the paper's), speed limit 4 m/s, acceleration
limit 4 m/s^2, robot radius 0.5 m (from the scenario), the same local-minimum monitor
settings. Each planner's own gains were then chosen by the same grid search on a tuning
suite (seed 1001, disjoint from the evaluation suite): the grid point with the highest
success rate, ties broken by the lower collision rate and then the lower median capture
time. ``docs/benchmarks.md`` lists the grids and the winners.
"""

from __future__ import annotations

from typing import Any

VEHICLE: dict[str, Any] = {"mass": 10.0, "max_speed_m_s": 4.0, "max_accel_m_s2": 4.0}

PLANNER_TABLES: dict[str, dict[str, Any]] = {
    "yin2009": {"name": "yin2009", **VEHICLE,
                "alpha_q": 3.0, "alpha_v": 5.0, "alpha_a": 4.0,
                "eta_1": 12.0, "eta_2": 15.0, "eta_3": 15.0, "rho_0": 4.0},
    "ge_cui2002": {"name": "ge_cui2002", **VEHICLE,
                   "gecui_alpha_p": 2.0, "gecui_alpha_v": 4.0, "gecui_eta": 12.0,
                   "gecui_rho_0": 4.0},
    "khatib1986": {"name": "khatib1986", **VEHICLE,
                   "khatib_xi": 1.0, "khatib_eta": 10.0, "khatib_rho_0": 4.0},
}

#: ORCA's settings (``apf_mav.bench.orca.OrcaParams`` fields).
ORCA: dict[str, Any] = {"k_p_per_s": 1.0, "time_horizon_s": 2.0, "neighbor_dist_m": 15.0,
                        "max_neighbors": 10, "safety_margin_m": 0.3}
