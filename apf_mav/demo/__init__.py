"""``apf-mav demo``: the mock autopilot with the world, and the companion(s), end to end, as
separate processes over real Zenoh and real MAVLink (a tool, like ``apf_mav.sim``)."""
