"""The intake marks the fleet's tracks cooperative (the safety filter's reciprocal rows)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from apf_mav.companion.intake import TrackIntake
from apf_mav.estimation import TrackTable
from apf_mav.io.encode import track_object

pytestmark = pytest.mark.unit


def sample(track_id: str, pos: list[float], stamp: float) -> bytes:
    obj = track_object(track_id, "obstacle", pos, velocity=[0.0, 0.0, 0.0], stamp=stamp,
                       position_std=0.1, velocity_std=0.1)
    return json.dumps(obj).encode()


def test_fleet_tracks_are_cooperative_world_tracks_are_not() -> None:
    intake = TrackIntake(TrackTable(), "apf/uav1/goal", "apf/fleet/uav1/state", "apf/fleet/")
    now = time.time()
    intake.ingest([
        ("apf/world/obstacles/a", sample("a", [5.0, 0.0, -2.0], now), now),
        ("apf/fleet/uav2/state", sample("uav2", [0.0, 5.0, -2.0], now), now),
        ("apf/fleet/uav1/state", sample("uav1", [1.0, 1.0, -2.0], now), now),  # our own
    ])
    view = intake.view(now, 2)
    assert (view.obstacle_tracks, view.fleet_tracks) == (1, 1)
    coop = view.obstacles.cooperative
    assert coop is not None and coop.dtype == np.bool_
    flags = dict(zip(view.obstacles.ids, coop.tolist(), strict=True))
    assert flags == {"a": False, "uav2": True}


def test_no_fleet_no_flags() -> None:
    intake = TrackIntake(TrackTable(), "apf/uav1/goal", "apf/fleet/uav1/state", "apf/fleet/")
    now = time.time()
    intake.ingest([("apf/world/obstacles/a", sample("a", [5.0, 0.0, -2.0], now), now)])
    assert intake.view(now, 2).obstacles.cooperative is None
