"""The pure core: potentials, forces, geometry and the planner step (numpy only).

Field and geometry (this package's math) and the boundary types (``apf_mav.core.types``)
are re-exported here; the planner lives in ``apf_mav.core.planner``, its configuration in
``apf_mav.core.params`` (named presets in ``apf_mav.core.presets``), the force models in
``apf_mav.core.forces`` and the implicit solve in ``apf_mav.core.implicit``.
"""

from apf_mav.core.baselines import (
    GeCuiParams,
    GeCuiRepulsionTerms,
    KhatibParams,
    KhatibRepulsionTerms,
    ge_cui_attraction,
    ge_cui_attraction_potential,
    ge_cui_repulsion,
    ge_cui_repulsion_potential,
    khatib_attraction,
    khatib_attraction_potential,
    khatib_repulsion,
    khatib_repulsion_potential,
)
from apf_mav.core.field import (
    AttractionParams,
    AttractionTerms,
    RepulsionParams,
    RepulsionTerms,
    attraction,
    attraction_potential,
    repulsion,
    repulsion_potential,
)
from apf_mav.core.geometry import (
    PolygonClosest,
    closest_point_polygon,
    closest_point_sphere,
    is_convex,
    polygon_surface_distance,
    surface_distance,
)
from apf_mav.core.types import (
    Obstacles,
    PlannerError,
    PlanStep,
    RobotState,
    TargetState,
)

__all__ = [
    "AttractionParams",
    "AttractionTerms",
    "GeCuiParams",
    "GeCuiRepulsionTerms",
    "KhatibParams",
    "KhatibRepulsionTerms",
    "Obstacles",
    "PlanStep",
    "PlannerError",
    "PolygonClosest",
    "RepulsionParams",
    "RepulsionTerms",
    "RobotState",
    "TargetState",
    "attraction",
    "attraction_potential",
    "closest_point_polygon",
    "closest_point_sphere",
    "ge_cui_attraction",
    "ge_cui_attraction_potential",
    "ge_cui_repulsion",
    "ge_cui_repulsion_potential",
    "is_convex",
    "khatib_attraction",
    "khatib_attraction_potential",
    "khatib_repulsion",
    "khatib_repulsion_potential",
    "polygon_surface_distance",
    "repulsion",
    "repulsion_potential",
    "surface_distance",
]
