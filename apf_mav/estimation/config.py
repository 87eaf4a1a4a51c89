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
        Stamps older than this are rejected.
    k_sigma : float
        Effective radius inflation: radius + k_sigma * (largest position sigma).
    max_tracks : int
        New tracks beyond this many are refused (a flood of ids cannot exhaust memory).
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
    max_tracks: int = Field(default=1000, ge=1)

    @model_validator(mode="after")
    def _check_relations(self) -> EstimationConfig:
        if self.confirm_m > self.confirm_n:
            raise ValueError(f"confirm_m ({self.confirm_m}) must be <= confirm_n "
                             f"({self.confirm_n})")
        if self.coast_after_s >= self.delete_after_s:
            raise ValueError(f"coast_after_s ({self.coast_after_s}) must be less than "
                             f"delete_after_s ({self.delete_after_s})")
        return self
