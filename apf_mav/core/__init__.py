"""The pure core: potentials, forces, geometry and the planner step (numpy only).

Field and geometry (this package's math) are re-exported here; the planner lives in
``apf_mav.core.planner`` and its configuration in ``apf_mav.core.params``.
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

__all__ = [
    "AttractionParams",
    "AttractionTerms",
    "GeCuiParams",
    "GeCuiRepulsionTerms",
    "KhatibParams",
    "KhatibRepulsionTerms",
    "PolygonClosest",
    "RepulsionParams",
    "RepulsionTerms",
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
