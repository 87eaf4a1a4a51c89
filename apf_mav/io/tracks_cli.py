"""``apf-mav tracks echo`` and ``apf-mav tracks publish``: tools for perception integrators.

Like ``ros2 topic echo/pub``: ``echo`` prints every track received on a key expression,
accepted or rejected with its reason (``--json``: one JSON object per line, see
docs/tracks.md), and with ``--estimate`` the filtered state of each track about once a
second. ``publish`` sends a synthetic moving track (constant acceleration or a circle,
with noise) for trying a set-up by hand.

Top-level imports stay light (argparse); Zenoh and numpy load inside the ``run_*``.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from apf_mav.estimation import TrackEstimate
    from apf_mav.io.codec import Decoded
    from apf_mav.io.zenoh_io import ZenohSettings


# ------------------------------------------------------------------ arguments
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # config/companion.toml's default [zenoh] listen


def _add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=[], metavar="EP",
                   help="endpoint to connect to (repeatable); with neither --connect, "
                   f"--listen nor --multicast-scouting: {DEFAULT_CONNECT}, where the "
                   "companion listens by default")
    g.add_argument("--listen", action="append", default=[], metavar="EP",
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default="peer")
    g.add_argument("--multicast-scouting", action="store_true",
                   help="discover peers by UDP multicast (off by default)")
    g.add_argument("--prefix", default="apf", help="key prefix (default apf)")


def _stop_after(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=int, default=None, metavar="N",
                   help="exit after N tracks (echo) or samples (publish)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S seconds")


def add_echo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("keyexpr", nargs="?", default=None,
                   help="key expression (default: every track key: <prefix>/*/goal, "
                   "<prefix>/world/obstacles/**, <prefix>/fleet/*/state)")
    p.add_argument("--json", action="store_true",
                   help='one JSON object per line: {"key", "accepted", "reason", "track"}')
    p.add_argument("--estimate", action="store_true",
                   help="also print each track's filtered state about once a second")
    p.add_argument("--ndim", type=int, choices=(2, 3), default=3,
                   help="axes filtered by --estimate (default 3)")
    _stop_after(p)
    _add_zenoh_arguments(p)


def add_publish_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", default="synthetic1", help="track id (default synthetic1)")
    p.add_argument("--role", choices=("goal", "obstacle"), default="obstacle")
    p.add_argument("--key", default=None,
                   help="key (default <prefix>/world/obstacles/<id>, or <prefix>/<vehicle>"
                   "/goal for --role goal)")
    p.add_argument("--vehicle", default="vehicle1", help="vehicle name for a goal's key")
    p.add_argument("--motion", choices=("constant", "circle"), default="constant",
                   help="constant acceleration (default) or a circle in the x-y plane")
    p.add_argument("--position", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar="M")
    p.add_argument("--velocity", type=float, nargs=3, default=[1.0, 0.0, 0.0], metavar="M_S")
    p.add_argument("--acceleration", type=float, nargs=3, default=[0.0, 0.0, 0.0],
                   metavar="M_S2")
    p.add_argument("--center", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar="M")
    p.add_argument("--radius-m", type=float, default=5.0, help="circle radius")
    p.add_argument("--angular-rate", type=float, default=0.5, help="circle rate, rad/s")
    p.add_argument("--rate-hz", type=float, default=50.0, help="samples per second (50)")
    p.add_argument("--noise-std", type=float, default=0.0,
                   help="Gaussian position noise, m per axis (also sent as position_std)")
    p.add_argument("--send-velocity", action="store_true",
                   help="include the (noisy) velocity in each message")
    p.add_argument("--velocity-noise-std", type=float, default=0.0)
    p.add_argument("--sphere-radius", type=float, default=None, help="send a sphere shape")
    p.add_argument("--epoch", type=float, default=None,
                   help="UNIX time of the motion's t = 0 (default: now)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--global", dest="global_ref", type=float, nargs=3, default=None,
                   metavar=("LAT", "LON", "ALT"),
                   help="send WGS84 global tracks (message v2): the motion's metres are NED "
                   "around this point (degrees, metres AMSL; e.g. the vehicle's home), each "
                   "sample converted to latitude, longitude, altitude")
    p.add_argument("--altitude-ref", choices=("amsl", "relative_home", "ellipsoid"),
                   default="amsl", help="altitude reference of --global tracks: amsl, "
                   "relative_home (above the --global point, taken as home) or ellipsoid "
                   "(needs --geoid-height)")
    p.add_argument("--geoid-height", type=float, default=None, metavar="M",
                   help="the geoid's height above the ellipsoid at the --global point, for "
                   "--altitude-ref ellipsoid")
    p.add_argument("--wait-matched", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for a subscriber before the first sample")
    _stop_after(p)
    _add_zenoh_arguments(p)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Fallback for a dispatcher that does not know the grouped names."""
    add_echo_arguments(p)


# ------------------------------------------------------------------- helpers
def _settings(args: argparse.Namespace) -> ZenohSettings | None:
    from pydantic import ValidationError

    from apf_mav.io.zenoh_io import ZenohSettings

    connect = args.connect
    if not (connect or args.listen or args.multicast_scouting):
        connect = [DEFAULT_CONNECT]
    try:
        return ZenohSettings(mode=args.mode, connect=connect, listen=args.listen,
                             multicast_scouting=args.multicast_scouting, prefix=args.prefix)
    except ValidationError as exc:
        for err in exc.errors():
            where = ".".join(str(x) for x in err["loc"])
            print(f"apf-mav tracks: {where}: {err['msg']}", file=sys.stderr)
        return None


class _StopFlag:
    """Set by SIGINT/SIGTERM while in the ``with`` block (the handler only sets the flag);
    the previous handlers are restored on exit."""

    def __init__(self) -> None:
        self.stop = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: object) -> None:
        self.stop = True


def _echo_line(key: str, d: Decoded, as_json: bool) -> str:
    import json

    from apf_mav.io.encode import measurement_to_json

    track = measurement_to_json(d.measurement) if d.measurement is not None else d.raw
    if as_json:
        return json.dumps({"key": key, "accepted": d.accepted, "reason": d.reason,
                           "track": track}, allow_nan=False)
    if d.measurement is None:
        return f"{key}  REJECTED  {d.reason}"
    m = d.measurement
    extra = "" if m.vel_ned_m_s is None else f" vel={_fmt(m.vel_ned_m_s)}"
    return f"{key}  accepted  {m.track_id} ({m.role}) stamp={m.stamp_s:.3f} " \
           f"pos={_fmt(m.pos_ned_m)}{extra}"


def _fmt(v: Any) -> str:
    return "[" + ", ".join(f"{float(x):.3f}" for x in v) + "]"


def _estimate_line(e: TrackEstimate, as_json: bool) -> str:
    import json

    import numpy as np

    sigma = float(np.sqrt(max(float(np.max(np.linalg.eigvalsh(e.pos_cov))), 0.0)))
    if as_json:
        return json.dumps({"estimate": {
            "key": e.source_key, "id": e.track_id, "role": e.role, "status": e.status,
            "stamp": e.stamp_s, "position": e.pos_ned_m.tolist(),
            "velocity": e.vel_ned_m_s.tolist(), "acceleration": e.acc_ned_m_s2.tolist(),
            "position_sigma_m": sigma, "radius_m": e.radius_m, "age_s": e.age_s}})
    return (f"estimate  {e.track_id} ({e.role}, {e.status}) pos={_fmt(e.pos_ned_m)} "
            f"vel={_fmt(e.vel_ned_m_s)} acc={_fmt(e.acc_ned_m_s2)} sigma={sigma:.3f} m "
            f"age={e.age_s:.2f} s")


# ----------------------------------------------------------------------- echo
def run_echo(args: argparse.Namespace) -> int:
    """Print tracks received on ``args.keyexpr`` until Ctrl-C, --count or --duration."""
    import time

    import zenoh

    from apf_mav.estimation import EstimationConfig, TrackTable
    from apf_mav.io.codec import CodecLimits, decode
    from apf_mav.io.zenoh_io import (
        TrackSubscriber,
        key_fleet_all,
        key_obstacles,
        open_session,
    )

    settings = _settings(args)
    if settings is None:
        return 2
    # By default the track keys only (not the companions' status or command keys): one
    # subscriber on the whole prefix, so samples keep their arrival order, filtered.
    p = settings.prefix
    keyexpr = args.keyexpr or f"{p}/**"
    wanted = None if args.keyexpr else [zenoh.KeyExpr(k) for k in (
        f"{p}/*/goal", key_obstacles(p), key_fleet_all(p))]
    table = TrackTable(EstimationConfig(ndim=args.ndim)) if args.estimate else None
    limits = CodecLimits()
    start = last_estimate = time.monotonic()
    printed = 0
    with _StopFlag() as flag, open_session(settings) as session, \
            TrackSubscriber(session, [keyexpr]) as sub:
        while not flag.stop:
            received = sub.drain()
            for key, payload, recv_s in received:
                if wanted is not None and not any(
                        zenoh.KeyExpr(key).intersects(w) for w in wanted):
                    continue
                for d in decode(payload, recv_s, limits, key):
                    print(_echo_line(key, d, args.json), flush=True)
                    printed += 1
                    if table is not None and d.measurement is not None:
                        table.ingest(d.measurement, recv_s)
            if table is not None and time.monotonic() - last_estimate >= 1.0:
                last_estimate = time.monotonic()
                for e in table.estimates(time.time()):
                    print(_estimate_line(e, args.json), flush=True)
            if args.count is not None and printed >= args.count:
                break
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            if not received:
                time.sleep(0.01)
    return 0


# -------------------------------------------------------------------- publish
def _truth(args: argparse.Namespace, t: float) -> tuple[Any, Any]:
    """True position and velocity of the synthetic motion at t seconds after the epoch."""
    import numpy as np

    if args.motion == "circle":
        c, r, w = np.array(args.center), args.radius_m, args.angular_rate
        pos = c + r * np.array([np.cos(w * t), np.sin(w * t), 0.0])
        vel = r * w * np.array([-np.sin(w * t), np.cos(w * t), 0.0])
        return pos, vel
    p0, v0, a0 = (np.array(x) for x in (args.position, args.velocity, args.acceleration))
    return p0 + v0 * t + 0.5 * a0 * t * t, v0 + a0 * t


def _encoder(args: argparse.Namespace) -> Any:
    """``encode_track`` for local tracks; with ``--global``, the same call signature
    turning the local-NED sample into a v2 global track around the ``--global`` point."""
    from apf_mav.io.encode import encode_global_track, encode_track
    from apf_mav.io.globaltrack import GeoFrame, GeoOrigin

    if args.global_ref is None:
        return encode_track
    lat0, lon0, alt0 = args.global_ref
    if not (abs(lat0) <= 90.0 and abs(lon0) <= 180.0 and -1e4 <= alt0 <= 1e5):
        raise ValueError(f"--global {lat0} {lon0} {alt0} is not a WGS84 point (lat within "
                         "90, lon within 180 degrees, altitude -1e4..1e5 m)")
    if args.altitude_ref == "ellipsoid" and args.geoid_height is None:
        raise ValueError("--altitude-ref ellipsoid needs --geoid-height (no geoid model is "
                         "available offline)")
    frame = GeoFrame(GeoOrigin(lat0, lon0, alt0, "configured"))

    def encode(id: str, role: str, pos: Any, velocity: Any = None, **kw: Any) -> bytes:
        lat, lon, alt = frame.from_ned(pos)
        if args.altitude_ref == "relative_home":
            alt -= alt0
        elif args.altitude_ref == "ellipsoid":
            alt += args.geoid_height
        vel = None if velocity is None else frame.rotation_from(lat, lon).T @ velocity
        return encode_global_track(id, role, lat, lon, alt, args.altitude_ref,
                                   velocity=vel, **kw)

    return encode


def run_publish(args: argparse.Namespace) -> int:
    """Publish the synthetic track at ``--rate-hz`` until Ctrl-C, --count or --duration."""
    import logging
    import time

    import numpy as np

    from apf_mav.io.zenoh_io import TrackPublisher, key_goal, key_obstacle, open_session

    try:
        encode = _encoder(args)
    except ValueError as exc:
        print(f"apf-mav tracks publish: {exc}", file=sys.stderr)
        return 2

    log = logging.getLogger("apf_mav.tracks.publish")
    settings = _settings(args)
    if settings is None:
        return 2
    if args.rate_hz <= 0 or args.noise_std < 0 or args.velocity_noise_std < 0:
        print("apf-mav tracks publish: --rate-hz must be > 0 and noise stds >= 0",
              file=sys.stderr)
        return 2
    key = args.key or (key_goal(settings.prefix, args.vehicle) if args.role == "goal"
                       else key_obstacle(settings.prefix, args.id))
    rng = np.random.default_rng(args.seed)
    epoch = time.time() if args.epoch is None else args.epoch
    shape = None if args.sphere_radius is None else {"type": "sphere",
                                                     "radius": args.sphere_radius}
    sent, period, start = 0, 1.0 / args.rate_hz, time.monotonic()
    with _StopFlag() as flag, open_session(settings) as session, \
            TrackPublisher(session, key) as pub:
        if args.wait_matched > 0 and not pub.wait_matched(args.wait_matched):
            log.warning("no subscriber on %s after %.1f s; publishing anyway", key,
                        args.wait_matched)
        while not flag.stop:
            stamp = time.time()
            pos, vel = _truth(args, stamp - epoch)
            pos = pos + rng.normal(0.0, args.noise_std, 3) if args.noise_std else pos
            vel_out = None
            if args.send_velocity:
                vel_out = vel + (rng.normal(0.0, args.velocity_noise_std, 3)
                                 if args.velocity_noise_std else 0.0)
            pub.put(encode(
                args.id, args.role, pos, velocity=vel_out, stamp=stamp,
                position_std=args.noise_std or None,
                velocity_std=(args.velocity_noise_std or None) if args.send_velocity else None,
                shape=shape))
            sent += 1
            if args.count is not None and sent >= args.count:
                break
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            time.sleep(max(0.0, start + sent * period - time.monotonic()))
    log.info("published %d samples on %s", sent, key)
    return 0
