"""apf-mav: a companion-computer planner for PX4 and ArduPilot vehicles.

Acceleration-aware artificial potential fields (Yin, Yin & Lin 2009) fed by Kalman-filtered
tracks over Eclipse Zenoh, flying the vehicle with MAVLink velocity setpoints.
"""

__version__ = "0.1.0"
