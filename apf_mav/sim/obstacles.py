"""The obstacles' true states over a run, chasers included.

Every motion of :mod:`apf_mav.scenario` but one is a function of time. A ``chaser``
reacts to the robot, so a run steps it: :meth:`ObstacleStates.at` is called once per
step, in time order, with the robot's position, and integrates each chaser from the
previous call to ``t`` in substeps of at most :data:`SUBSTEP_S` towards that position
(held over the interval). The law: the desired velocity is ``max_speed`` straight at the
robot (zero once its ``chase_s`` is over: it brakes to rest); the acceleration turns the
velocity towards it, ``a = (v_des - v) / h`` clipped to ``|a| <= max_accel`` (so the
speed never exceeds ``max_speed`` and the acceleration bound holds exactly).
Deterministic: the same calls give the same states.

:func:`truth_trajectory` turns a run's true states into what :mod:`apf_mav.outcome`
scores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apf_mav.outcome import Trajectory, clearance_rows, min_clearance
from apf_mav.scenario import Chaser, Kinematics, Scenario

#: The longest integration substep of a chaser (s).
SUBSTEP_S = 0.02


@dataclass(slots=True)
class _ChaserState:
    spec: Chaser
    pos: np.ndarray
    vel: np.ndarray

    elapsed_s: float = 0.0

    def accel(self, target: np.ndarray, h: float) -> np.ndarray:
        gap = target - self.pos
        dist = float(np.linalg.norm(gap))
        chasing = self.spec.chase_s is None or self.elapsed_s < self.spec.chase_s
        v_des = (gap * (self.spec.max_speed_m_s / dist) if dist > 1e-9 and chasing
                 else np.zeros_like(gap))
        dv = v_des - self.vel
        need = float(np.linalg.norm(dv))
        limit = self.spec.max_accel_m_s2
        if need <= limit * h:
            return dv / h
        return dv * (limit / need)

    def advance(self, target: np.ndarray, span_s: float) -> None:
        steps = max(1, int(np.ceil(span_s / SUBSTEP_S - 1e-9)))
        h = span_s / steps
        for _ in range(steps):
            a = self.accel(target, h)
            self.pos = self.pos + self.vel * h + 0.5 * a * h * h
            self.vel = self.vel + a * h
            self.elapsed_s += h


class ObstacleStates:
    """The true kinematics of a scenario's obstacles, step by step (see the module)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        n = scenario.ndim
        self._chasers: dict[int, _ChaserState] = {}
        for k, obs in enumerate(scenario.obstacles):
            spec = obs.motion.spec
            if isinstance(spec, Chaser):
                vel = np.asarray(spec.velocity, float) if spec.velocity else np.zeros(n)
                self._chasers[k] = _ChaserState(spec, np.asarray(spec.position, float), vel)
        self._t = 0.0

    def at(self, t_s: float, robot_pos_m: np.ndarray) -> list[Kinematics]:
        """Every obstacle's kinematics at ``t_s`` (s, not before the previous call)."""
        if t_s < self._t - 1e-12:
            raise ValueError(f"obstacle states go forward in time: {t_s} < {self._t}")
        target = np.asarray(robot_pos_m, float)
        span = t_s - self._t
        out: list[Kinematics] = []
        for k, obs in enumerate(self.scenario.obstacles):
            ch = self._chasers.get(k)
            if ch is None:
                out.append(obs.motion.at(t_s))
                continue
            if span > 0.0:
                ch.advance(target, span)
            out.append(Kinematics(ch.pos.copy(), ch.vel.copy(), ch.accel(target, SUBSTEP_S)))
        self._t = max(self._t, t_s)
        return out


def truth_trajectory(scenario: Scenario, t_s: np.ndarray, robot_pos_m: np.ndarray,
                     robot_vel_m_s: np.ndarray, obstacle_pos_m: np.ndarray) -> Trajectory:
    """The :class:`apf_mav.outcome.Trajectory` of a run from its true states.

    ``t_s`` (k,) scenario times; ``robot_pos_m``/``robot_vel_m_s`` (k, n) the robot's true
    state; ``obstacle_pos_m`` (k, m, n) the obstacles' true positions (for chasers, the
    ones the run flew). The goal's kinematics come from the scenario, the clearance from
    :func:`apf_mav.outcome.clearance_rows`: what any way of flying a scenario (the offline
    runner, ORCA, the daemon's chain) hands to :func:`apf_mav.outcome.summarize`.
    """
    t = np.asarray(t_s, float).reshape(-1)
    q = np.asarray(robot_pos_m, float).reshape(t.size, -1)
    goal = [scenario.goal.at(float(x)) for x in t]
    obs = np.asarray(obstacle_pos_m, float).reshape(t.size, len(scenario.obstacles), q.shape[1])
    clear = min_clearance(clearance_rows(q, scenario.spec.robot.radius_m, obs,
                                         scenario.shapes()))
    return Trajectory(t, q, np.asarray(robot_vel_m_s, float).reshape(q.shape),
                      np.array([g.pos for g in goal]).reshape(q.shape),
                      np.array([g.vel for g in goal]).reshape(q.shape),
                      np.array([g.acc for g in goal]).reshape(q.shape), clear)
