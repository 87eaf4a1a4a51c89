"""The planner settings the benchmark runs, chosen by the tuning search (``tune.py``).

The tuned gains are the ``bench_tuned_*`` presets of ``apf_mav.core.presets``.

Every planner flies the same vehicle: mass 10 (the paper's), speed limit 4 m/s,
acceleration limit 4 m/s^2, robot radius 0.5 m (from the scenario), the default
local-minimum monitor. Each planner's own gains were chosen by the same two-round search
(``apf-mav bench --tune``) on a tuning suite (seed 1001, 32 scenarios, disjoint from the
evaluation suite): round 1 scales the defaults' attraction gains by {0.5, 1, 2, 4}, the
repulsion gains by {1, 2, 4} and takes rho_0 in {3, 5} m; round 2 scales the round-1
winner's attraction and repulsion by {0.5, 1, 2}. The winner has the highest success rate,
then the lowest collision rate, then the shortest median capture time. ORCA's grid: pursuit
gain {0.5, 1, 2} /s, time horizon {1, 2, 4} s, radius margin {0.1, 0.3, 0.6} m.

Results of the search (tuning suite): yin2009 success 0.69, collisions 0.06 (attraction
x4, repulsion x4, rho_0 5 m); ge_cui2002 0.88 / 0.12 (x4, x2, 3 m); khatib1986 0.00 /
0.12 (xi x0.25, eta x8, 5 m: no gain setting captures, the field has no damping);
ORCA 1.00 / 0.00.
"""

from __future__ import annotations

from typing import Any

#: The benchmark's vehicle (``[planner.vehicle]``; the radius comes from each scenario).
VEHICLE: dict[str, Any] = {"mass": 10.0, "max_speed_m_s": 4.0, "max_accel_m_s2": 4.0}

#: Each model's tuned gains: the presets of ``apf_mav.core.presets`` (moved there so that a
#: user can pick them by name), on the benchmark's vehicle.
PLANNER_TABLES: dict[str, dict[str, Any]] = {
    "yin2009": {"preset": "bench_tuned_yin2009", "vehicle": VEHICLE},
    "ge_cui2002": {"preset": "bench_tuned_ge_cui2002", "vehicle": VEHICLE},
    "khatib1986": {"preset": "bench_tuned_khatib1986", "vehicle": VEHICLE},
}

#: The paper's own Fig. 12 gains (the PlannerConfig defaults) on the same vehicle, run as
#: the extra row ``yin2009_paper`` so the effect of the tuning is visible.
PAPER_TABLE: dict[str, Any] = {"preset": "paper_fig12", "vehicle": VEHICLE}

#: ORCA's settings (``apf_mav.bench.orca.OrcaParams`` fields).
ORCA: dict[str, Any] = {"k_p_per_s": 1.0, "time_horizon_s": 4.0, "neighbor_dist_m": 15.0,
                        "max_neighbors": 10, "safety_margin_m": 0.1}
