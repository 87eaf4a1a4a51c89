"""The autopilots' velocity loops (sitl/vehicle_loops.py) against closed forms.

PX4: unsaturated, the loop is linear: with a = a_sp / (tau s + 1) (attitude response,
tau = 1 / MC_ROLL_P) and a_sp = P e + I int(e) - D a, the velocity step response is the
transfer function H(s) = (P s + I) / (tau s^3 + (1 + D) s^2 + P s + I); the mock's
discrete loop follows it within 3 % of the step at 50 Hz and converges to it (first
order in the step: within 0.8 % at 200 Hz). A 5 m/s step asks 9 m/s^2
at first: below the tilt limit (g tan 45 deg), so no MPC_ACC_HOR limit shows (PX4 applies
none to offboard setpoints). A 20 m/s step never exceeds g tan(MPC_TILTMAX_AIR).

ArduCopter: the shaped target's acceleration rises at PSC_JERK_XY until WPNAV_ACCEL
(A / J = 0.5 s), then holds it: the vehicle's acceleration in the cruise phase is
WPNAV_ACCEL within 2 %, and at 0.2 s it is at most J * 0.2 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from sitl.params import ParamStore
from sitl.vehicle_loops import ArduCopterVelocityLoop, Px4VelocityLoop, VelocityLoop

pytestmark = pytest.mark.unit

DT = 0.02
G = 9.80665


def _run(loop: VelocityLoop, params: ParamStore, step: float, seconds: float,
         dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.zeros(3)
    lim = params.limits()
    ts, vs, accs = [], [], []
    for k in range(round(seconds / dt)):
        v_new, _ = loop.step(v, np.array([step, 0.0, 0.0]), np.zeros(3), dt, lim)
        accs.append((v_new[0] - v[0]) / dt)
        v = v_new
        ts.append((k + 1) * dt)
        vs.append(v[0])
    return np.array(ts), np.array(vs), np.array(accs)


@pytest.mark.parametrize("step", [1.0, 5.0])
def test_px4_loop_is_its_transfer_function(step: float) -> None:
    params = ParamStore("px4", "multicopter")
    p, i, d = (params.get(n) for n in ("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC",
                                       "MPC_XY_VEL_D_ACC"))
    tau = 1.0 / params.get("MC_ROLL_P")
    h = signal.lti([p, i], [tau, 1.0 + d, p, i])
    for dt, tol in ((DT, 0.03), (DT / 4, 0.008)):
        ts, vs, _ = _run(Px4VelocityLoop(params), params, step, 8.0, dt)
        _, expected = signal.step(h, T=ts)
        assert np.max(np.abs(vs - step * expected)) < tol * step
    t63 = ts[np.argmax(vs >= 0.632 * step)]
    print(f"PX4 step {step} m/s: 63 % at {t63:.2f} s, peak {vs.max() / step - 1:+.1%}")


def test_px4_loop_acceleration_is_limited_by_the_tilt_only() -> None:
    params = ParamStore("px4", "multicopter", {"MPC_XY_VEL_MAX": 20.0})
    _, _, accs = _run(Px4VelocityLoop(params), params, 20.0, 4.0)
    limit = G * math.tan(math.radians(params.get("MPC_TILTMAX_AIR")))
    assert accs.max() <= limit + 1e-9
    assert accs.max() > 0.95 * limit  # it gets there: no smaller limit in between


def test_arducopter_loop_jerk_then_wpnav_accel() -> None:
    params = ParamStore("ardupilot", "multicopter")
    accel = params.get("WPNAV_ACCEL") / 100.0
    jerk = params.get("PSC_JERK_XY")
    ts, vs, accs = _run(ArduCopterVelocityLoop(params), params, 10.0, 3.0)
    cruise = ts > 2.0  # after the jerk phase (0.5 s) and the tracking transient
    assert np.all(np.abs(accs[cruise] - accel) < 0.02 * accel)
    assert accs[ts <= 0.2 + 1e-9].max() <= jerk * 0.2 + 1e-9
    t63 = ts[np.argmax(vs >= 0.632)]
    print(f"ArduCopter: 1 m/s of a 10 m/s step at {t63:.2f} s, cruise {accs[cruise].mean():.2f}")
