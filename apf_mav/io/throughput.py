"""Measurements of the track path's cost (issue 13 items 2 and 6), for ``apf-mav bench``.

:func:`ingest_throughput` is sustained tracks per second through ``codec.decode`` +
``TrackTable.ingest_many`` with ``n_ids`` distinct ids, every id sending once per frame
(plus, once per frame, the tick's ``prune`` + ``snapshot``). :func:`table_costs` is the
table's own cost: predict + update per track (one at a time, and batched), and one
snapshot at 10 and 1000 tracks. Both run on a virtual clock (no sleeping, no network),
return plain dicts of numbers and assert nothing: speed is reported, never tested.
Times are CPU time of this process (``time.process_time``), so that a machine shared
with other work does not count its waiting; wall-clock rates are given too.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np

from apf_mav.estimation import EstimationConfig, Measurement, TrackTable
from apf_mav.io.codec import CodecLimits, decode
from apf_mav.io.encode import encode_track

T0 = 1_800_000_000.0


def _frames(n_ids: int, n_frames: int, dt_s: float, seed: int) -> list[list[bytes]]:
    rng = np.random.default_rng(seed)
    start = rng.uniform(-200.0, 200.0, (n_ids, 3))
    vel = rng.uniform(-5.0, 5.0, (n_ids, 3))
    return [[encode_track(f"obs{i}", "obstacle", start[i] + vel[i] * k * dt_s
                          + rng.normal(0.0, 0.1, 3), stamp=T0 + k * dt_s, position_std=0.1)
             for i in range(n_ids)] for k in range(n_frames)]


def ingest_throughput(n_ids: int = 1000, duration_s: float = 3.0, frame_dt_s: float = 0.05,
                      n_frames: int = 40, ndim: Literal[2, 3] = 3, seed: int = 0) -> dict[str, Any]:
    """Sustained tracks/s through decode + ingest with ``n_ids`` ids (see module doc).

    ``n_frames`` frames of ``n_ids`` messages are encoded first; they are replayed until
    ``duration_s`` of work has run, each replay into a fresh table (so the objects never
    jump back). Rates are given per second of CPU time of this process (``*_cpu``, fair
    on a shared machine) and of wall time. Returns ``tracks_per_s_cpu`` (decode +
    ingest_many), ``tracks_per_s_with_tick_cpu`` (plus one prune + snapshot per frame),
    the same per wall second, ``decode_us``, ``ingest_us`` (CPU per track),
    ``tick_us_per_frame``, ``accepted`` (fraction), ``frames``, ``tracks``.
    """
    cfg = EstimationConfig(ndim=ndim, max_tracks=max(1000, n_ids))
    limits = CodecLimits.for_estimation(cfg)
    frames = _frames(n_ids, n_frames, frame_dt_s, seed)
    table = TrackTable(cfg)
    cpu = {"decode": 0.0, "ingest": 0.0, "tick": 0.0}
    wall = 0.0
    tracks = accepted = k = 0
    key = "apf/world/obstacles"
    while cpu["decode"] + cpu["ingest"] + cpu["tick"] < duration_s:
        if k and k % n_frames == 0:
            table = TrackTable(cfg)
        now = T0 + (k % n_frames) * frame_dt_s
        w0, c0 = time.perf_counter(), time.process_time()
        ms: list[Measurement] = []
        for p in frames[k % n_frames]:
            for d in decode(p, now, limits, source_key=key):
                if d.measurement is not None:
                    ms.append(d.measurement)
        c1 = time.process_time()
        results = table.ingest_many(ms, now)
        c2 = time.process_time()
        table.prune(now)
        table.snapshot(now)
        c3, w3 = time.process_time(), time.perf_counter()
        cpu["decode"] += c1 - c0
        cpu["ingest"] += c2 - c1
        cpu["tick"] += c3 - c2
        wall += w3 - w0
        tracks += n_ids
        accepted += sum(ok for ok, _ in results)
        k += 1
    work = cpu["decode"] + cpu["ingest"]
    return {"n_ids": n_ids, "frames": k, "tracks": tracks,
            "tracks_per_s_cpu": tracks / work,
            "tracks_per_s_with_tick_cpu": tracks / (work + cpu["tick"]),
            "tracks_per_s_wall_with_tick": tracks / wall,
            "decode_us": 1e6 * cpu["decode"] / tracks, "ingest_us": 1e6 * cpu["ingest"] / tracks,
            "tick_us_per_frame": 1e6 * cpu["tick"] / k, "accepted": accepted / tracks}


def _timed(fn: Any, repeat: int) -> float:
    """Best of 3 runs of ``repeat`` calls, CPU seconds per call."""
    best = math.inf
    for _ in range(3):
        t0 = time.process_time()
        for _ in range(repeat):
            fn()
        best = min(best, (time.process_time() - t0) / repeat)
    return best


def table_costs(ndim: Literal[2, 3] = 3, repeat: int = 2000) -> dict[str, float]:
    """CPU microseconds: ``update_one_us`` (ingest of one measurement: predict + gate +
    update), ``update_batched_us`` (per track, 1000 tracks per ``ingest_many``),
    ``snapshot_10_us``, ``snapshot_1000_us``."""
    cfg = EstimationConfig(ndim=ndim, max_tracks=2000, delete_after_s=1e6, coast_after_s=1e5,
                           max_age_s=1e9)
    out: dict[str, float] = {}
    table = TrackTable(cfg)
    table.ingest(Measurement("a", "obstacle", T0, np.zeros(3), pos_std_m=0.1), T0)
    step = [0]

    def one() -> None:
        step[0] += 1
        s = T0 + 0.05 * step[0]
        table.ingest(Measurement("a", "obstacle", s, np.array([0.01 * step[0], 0.0, 0.0]),
                                 pos_std_m=0.1), s)

    out["update_one_us"] = 1e6 * _timed(one, repeat)
    big = TrackTable(cfg)
    base = [Measurement(f"o{i}", "obstacle", T0, np.array([float(i), 0.0, 0.0]),
                        pos_std_m=0.1) for i in range(1000)]
    big.ingest_many(base, T0)
    frame = [0]

    def batch() -> None:
        frame[0] += 1
        s = T0 + 0.05 * frame[0]
        big.ingest_many([Measurement(m.track_id, "obstacle", s, m.pos_ned_m, pos_std_m=0.1)
                         for m in base], s)

    out["update_batched_us"] = 1e6 * _timed(batch, max(3, repeat // 200)) / 1000
    small = TrackTable(cfg)
    small.ingest_many(base[:10], T0)
    out["snapshot_10_us"] = 1e6 * _timed(lambda: small.snapshot(T0 + 0.1), repeat)
    out["snapshot_1000_us"] = 1e6 * _timed(lambda: big.snapshot(T0 + 0.1), repeat // 10)
    return out
