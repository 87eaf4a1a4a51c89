"""The world's simulated sensor: noisy, lossy, late track measurements (pure, seeded).

The world samples every track (each vehicle's goal, every obstacle) on a fixed grid at
the sensor rate. For each sample and track the sensor draws, from that track's own
random stream (seeded by the world seed and the track's key, so adding a track does not
change another track's noise):

- a dropout: the sample is lost with probability ``dropout_probability``;
- Gaussian noise on the position (std ``position_std_m`` per axis) and, when velocity is
  published, on the velocity (std ``velocity_std_m_s`` per axis). In a 2-D scenario only
  the horizontal axes (north, east) are noisy; z is the scenario plane's height exactly.

A kept sample is stamped with its true measurement time (UNIX epoch seconds) and is due
for publication ``latency_s`` later. The message carries the noise stds it was made with
(``position_std``, ``velocity_std``), so the estimator weighs it correctly.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from apf_mav.scenario import Kinematics


@dataclass(frozen=True, slots=True)
class SensorSettings:
    """Sensor model parameters. Rates in Hz, stds in m and m/s, latency in s."""

    rate_hz: float = 20.0
    position_std_m: float = 0.05
    velocity_std_m_s: float = 0.05
    dropout_probability: float = 0.0
    latency_s: float = 0.0
    publish_velocity: bool = True

    def __post_init__(self) -> None:
        checks = [
            ("rate_hz", self.rate_hz > 0.0),
            ("position_std_m", self.position_std_m >= 0.0),
            ("velocity_std_m_s", self.velocity_std_m_s >= 0.0),
            ("dropout_probability", 0.0 <= self.dropout_probability < 1.0),
            ("latency_s", self.latency_s >= 0.0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"sensor setting {name} out of range: {getattr(self, name)!r}")


@dataclass(frozen=True, slots=True)
class TrackSample:
    """One measurement ready to encode: 3-vectors in local NED, stamp in epoch seconds."""

    key: str
    track_id: str
    role: str
    stamp_s: float
    due_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray | None
    position_std_m: float | None
    velocity_std_m_s: float | None


class TrackSensor:
    """Turns true kinematics into measurements; one random stream per track key.

    Parameters
    ----------
    settings : the sensor model.
    ndim : the scenario's dimension (2: noise on north/east only, z = ``plane_z_ned_m``).
    seed : the world seed; the same seed gives the same draws for the same sample order.
    plane_z_ned_m : z (down, m) of a 2-D scenario's plane in local NED.
    """

    def __init__(self, settings: SensorSettings, ndim: int, seed: int,
                 plane_z_ned_m: float = 0.0) -> None:
        self.settings = settings
        self.ndim = ndim
        self.seed = int(seed)
        self.plane_z_ned_m = float(plane_z_ned_m)
        self._rngs: dict[str, np.random.Generator] = {}
        self.samples = 0
        self.dropped = 0

    def reset(self) -> None:
        """Restart every track's random stream and the counters (the world calls this at
        the scenario's t = 0, so the run's draws do not depend on how long it waited)."""
        self._rngs.clear()
        self.samples = 0
        self.dropped = 0

    def _rng(self, key: str) -> np.random.Generator:
        rng = self._rngs.get(key)
        if rng is None:
            ss = np.random.SeedSequence([self.seed, zlib.crc32(key.encode("utf-8"))])
            rng = self._rngs[key] = np.random.default_rng(ss)
        return rng

    def to_ned(self, x: np.ndarray) -> np.ndarray:
        """A scenario vector (ndim,) as a local NED 3-vector (2-D: z = the plane)."""
        out = np.zeros(3)
        out[: self.ndim] = np.asarray(x, float)[: self.ndim]
        if self.ndim == 2:
            out[2] = self.plane_z_ned_m
        return out

    def measure(self, key: str, track_id: str, role: str, truth: Kinematics,
                stamp_s: float) -> TrackSample | None:
        """One sample of one track at its true time ``stamp_s``; None if dropped."""
        s = self.settings
        rng = self._rng(key)
        lost = rng.random() < s.dropout_probability
        noise_p = rng.normal(0.0, 1.0, self.ndim) * s.position_std_m
        noise_v = rng.normal(0.0, 1.0, self.ndim) * s.velocity_std_m_s
        self.samples += 1
        if lost:
            self.dropped += 1
            return None
        pos = self.to_ned(np.asarray(truth.pos, float)[: self.ndim] + noise_p)
        vel = None
        if s.publish_velocity:
            vel = np.zeros(3)
            vel[: self.ndim] = np.asarray(truth.vel, float)[: self.ndim] + noise_v
        return TrackSample(
            key=key, track_id=track_id, role=role, stamp_s=stamp_s,
            due_s=stamp_s + s.latency_s, pos_ned_m=pos, vel_ned_m_s=vel,
            position_std_m=s.position_std_m if s.position_std_m > 0.0 else None,
            velocity_std_m_s=(s.velocity_std_m_s if vel is not None and s.velocity_std_m_s > 0.0
                              else None))
