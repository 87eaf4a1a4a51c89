"""Estimation settings: one frozen, validated model with a default for every field."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class EstimationConfig(BaseModel):
    """Settings of the track table and its constant-acceleration Kalman filters.

    Unknown keys are refused by name (``extra='forbid'``); every number is range checked.
    The companion's config nests this model as its ``[estimation]`` table.

    Attributes
    ----------
    ndim : {2, 3}
        Filtered axes: 2 = (north, east), 3 = (north, east, down).
    jerk_psd_m2_s5 : float
        Spectral density q of the white-noise jerk driving each axis (filterpy's
        ``Q_continuous_white_noise(3, dt, q)``). Larger follows manoeuvres faster, smooths
        less.
    default_pos_std_m, default_vel_std_m_s, default_acc_std_m_s2 : float
        Measurement noise (1 sigma per axis) used when a message gives no std field.
    init_vel_std_m_s, init_acc_std_m_s2 : float
        Prior 1-sigma of velocity and acceleration of a new track when not measured.
    gate_probability : float
        Mahalanobis gate: a measurement whose squared innovation distance exceeds the
        chi-square quantile of this probability (dof = measured components) is rejected.
    max_consecutive_gated : int
        After this many gated-out measurements in a row the track is re-initialised from
        the next one (the object jumped, or the track was lost).
    confirm_m, confirm_n : int
        M-of-N confirmation: a tentative track is confirmed after M accepted updates
        within its first N measurements, and deleted if that fails.
    coast_after_s, delete_after_s : float
        Without updates a track is 'coasting' after ``coast_after_s`` (its covariance
        keeps growing) and deleted after ``delete_after_s``.
    skew_budget_s : float
        Stamps more than this far in the future (relative to the receive clock) are
        rejected.
    max_age_s : float
        Stamps older than this, or than ``delete_after_s`` if that is smaller, are
        rejected (``effective_max_age_s``).
    k_sigma : float
        Effective radius inflation: radius + k_sigma * (largest position sigma).
    max_tracks : int
        At most this many tracks (a flood of ids cannot exhaust memory). When the table
        is full a new obstacle evicts the least threatening obstacle if it is itself more
        threatening (see ``TrackTable``), else it is refused; both are counted.
    max_goal_tracks : int
        At most this many goal-role tracks (``min(max_goal_tracks, max_tracks)``): goals
        are never evicted by obstacles, so a cap keeps a flood of goal ids from taking
        the table. New goal ids beyond it are refused (``rejected_full``).
    evict_horizon_s : float
        Threat of a track for eviction: its closest approach to the vehicle within this
        horizon (both moving at their estimated velocities), minus its radius.
    clock_step_threshold_s : float
        A change of the wall-minus-monotonic clock offset larger than this between two
        ``TrackTable.observe_clocks`` calls is a wall-clock step: the tracks' stamps are
        re-based by it (counted as ``clock_steps``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    ndim: Literal[2, 3] = 3
    jerk_psd_m2_s5: float = Field(default=0.5, gt=0.0, le=1e6)
    default_pos_std_m: float = Field(default=0.5, gt=0.0, le=1e4)
    default_vel_std_m_s: float = Field(default=0.5, gt=0.0, le=1e4)
    default_acc_std_m_s2: float = Field(default=1.0, gt=0.0, le=1e4)
    init_vel_std_m_s: float = Field(default=5.0, gt=0.0, le=1e4)
    init_acc_std_m_s2: float = Field(default=2.0, gt=0.0, le=1e4)
    gate_probability: float = Field(default=0.9999, gt=0.5, lt=1.0)
    max_consecutive_gated: int = Field(default=10, ge=1)
    confirm_m: int = Field(default=3, ge=1)
    confirm_n: int = Field(default=5, ge=1)
    coast_after_s: float = Field(default=0.5, gt=0.0)
    delete_after_s: float = Field(default=3.0, gt=0.0)
    skew_budget_s: float = Field(default=0.5, ge=0.0)
    max_age_s: float = Field(default=5.0, gt=0.0)
    k_sigma: float = Field(default=3.0, ge=0.0, le=10.0)
    max_tracks: int = Field(default=1000, ge=1, le=1_000_000)
    max_goal_tracks: int = Field(default=16, ge=1)
    evict_horizon_s: float = Field(default=2.0, ge=0.0, le=60.0)
    clock_step_threshold_s: float = Field(default=0.25, gt=0.0)

    @property
    def effective_max_age_s(self) -> float:
        """The oldest stamp accepted: ``min(max_age_s, delete_after_s)`` (an older one
        would make a track that the next prune deletes)."""
        return min(self.max_age_s, self.delete_after_s)

    @model_validator(mode="after")
    def _check_relations(self) -> EstimationConfig:
        if self.confirm_m > self.confirm_n:
            raise ValueError(f"confirm_m ({self.confirm_m}) must be <= confirm_n "
                             f"({self.confirm_n})")
        if self.coast_after_s >= self.delete_after_s:
            raise ValueError(f"coast_after_s ({self.coast_after_s}) must be less than "
                             f"delete_after_s ({self.delete_after_s})")
        return self
