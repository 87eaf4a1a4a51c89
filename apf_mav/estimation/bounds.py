"""Physical ranges of every number in a track (part of the track message v1 contract).

The JSON Schema (``apf_mav/schemas/track-v1.json``) states the same numbers (a unit test
checks that they agree); the codec refuses anything outside them with a reason naming the
field, and the track table refuses them from any other caller. They are generous for
anything a vehicle can meet and small enough that no arithmetic on them overflows: the
largest product the filters or the polygon check form is about 1e12 (a squared
position), far from the float limit of 1e308.
"""

from __future__ import annotations

MAX_ABS_POSITION_M = 1.0e6          # 1000 km from the local NED origin, per axis
MAX_ABS_VELOCITY_M_S = 1.0e3        # about Mach 3, per axis
MAX_ABS_ACCELERATION_M_S2 = 1.0e3   # about 100 g, per axis
MIN_STD = 1.0e-3                    # 1 mm, 1 mm/s: no sensor reports better; keeps S > 0
MAX_POSITION_STD_M = 1.0e4
MAX_VELOCITY_STD_M_S = 1.0e3
MAX_RADIUS_M = 1.0e4                # a sphere of 10 km radius
MAX_ABS_VERTEX_M = 1.0e4            # polygon vertices, relative to the position, per axis
MIN_STAMP_S = 0.0                   # UNIX epoch seconds ...
MAX_STAMP_S = 1.0e10                # ... up to the year 2286
