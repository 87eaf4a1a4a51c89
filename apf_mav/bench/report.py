"""``bench.json``: its layout, a checker for it, the machine record and the plots.

Layout (times in microseconds or milliseconds as the key says; ``null`` where a part could
not be measured, with a line in ``notes`` saying why)::

    {"modes": {"exact" | "chain": {
         "available": bool, "ran": bool, "detail": str, "runs": int, "seconds": float,
         "quality": {"<planner>": QUALITY},                 # {} when the mode did not run
         "quality_by_family": {"<family>": {"<planner>": QUALITY}},
         "quality_by_ndim": {"2" | "3": {"<planner>": QUALITY}},
         "assumed_collisions": [{"scenario", "planner", "family", "collisions",
                                 "min_clearance_m"}, ...]}},  # inside the assumptions
     "suite": {"seed", "scenarios", "tuning_seed", "filter_assumptions": {...},
               "families": {"<family>": {"scenarios", "assumptions_hold",
                                         "violations": {"fast", "accel", "spawn", "pincer"}}},
               "labels": {"<scenario>": {"family", "ndim", "assumptions_hold",
                                         "violations": [...]}}},
     "compute": {"tick_us": {"1": {"p50", "p99"}, "10": ..., "100": ..., "1000": ...},
                 "kf_update_us": {"p50", "p99"}, "decode_us": {"p50", "p99"},
                 "subgoal_tick_us": {"p50", "p99"},   # Planner.step with the subgoal search
                 "safety_filter_us": {"10": {"p50", "p99"}, "1000": ...},  # the filter alone
                 "naive": {"tick_us": {...same sizes...}, "kf_update_us", "decode_us"},
                 "ratio_p50": {"tick": {"1": float, ...}, "kf_update", "decode"}},
     "latency_ms": {"p50", "p99"}, "jitter_ms": {"p50", "p99"}, "rss_mb": float,
     "machine": {"cpu_model", "cores", "python", "numpy", "platform", "date"},
     "config": {"seed", "scenarios", "quick", "modes", "planners", "orca", ...},
     "notes": [str, ...]}

    QUALITY = {"success_rate", "collision_rate", "min_clearance_m_median",
               "min_clearance_m_p5", "time_to_capture_s_median",
               "final_velocity_error_m_s_median", "final_acceleration_error_m_s2_median",
               "path_length_m_median", "control_effort_median", "n_runs",
               "collision_runs", "assumed_runs", "assumed_collision_runs",
               "assumed_collision_rate", "assumed_success_rate", "violated_collision_rate"}

The ``assumed_*`` keys count the runs whose scenario lies inside the safety filter's
assumptions (:mod:`apf_mav.bench.assumptions`), ``violated_*`` the others.
``control_effort`` is the integral of the squared robot acceleration, sum |a_k|^2 dt in
m^2/s^3, with a_k the change of the robot's velocity over one step divided by dt: the
same definition for every planner whatever its internals (:mod:`apf_mav.outcome`).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

QUALITY_KEYS = (
    "success_rate", "collision_rate", "min_clearance_m_median", "min_clearance_m_p5",
    "time_to_capture_s_median", "final_velocity_error_m_s_median",
    "final_acceleration_error_m_s2_median", "path_length_m_median", "control_effort_median",
    "assumed_collision_rate", "assumed_success_rate", "violated_collision_rate",
)
#: Quality keys that may be ``null`` (no captured run; no run inside or outside the
#: filter's assumptions).
NULLABLE_QUALITY_KEYS = frozenset({"time_to_capture_s_median", "assumed_collision_rate",
                                   "assumed_success_rate", "violated_collision_rate"})
QUALITY_RATES = ("success_rate", "collision_rate", "assumed_collision_rate",
                 "assumed_success_rate", "violated_collision_rate")
QUALITY_COUNTS = ("n_runs", "collision_runs", "assumed_runs", "assumed_collision_runs")
MODE_NAMES = ("exact", "chain")
TICK_SIZES = ("1", "10", "100", "1000")
PERCENTILE_KEYS = ("p50", "p99")
TOP_KEYS = ("modes", "suite", "compute", "latency_ms", "jitter_ms", "rss_mb", "machine",
            "config", "notes")
MACHINE_KEYS = ("cpu_model", "cores", "python", "numpy", "platform", "date")


class BenchFormatError(ValueError):
    """``bench.json`` does not have the documented layout; the message says where."""


def machine_info() -> dict[str, Any]:
    """CPU model, core count, Python and numpy versions, OS and the UTC date."""
    import numpy as np

    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu_model": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def percentiles(values: Sequence[float], scale: float = 1.0) -> dict[str, float | None]:
    """``{"p50", "p99"}`` of ``values`` times ``scale``; both ``None`` for no values."""
    import numpy as np

    if len(values) == 0:
        return {"p50": None, "p99": None}
    arr = np.asarray(values, dtype=float) * scale
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99))}


def write_bench(path: Path, data: Mapping[str, Any]) -> None:
    """Check ``data`` against the layout and write it as indented JSON (no NaN allowed)."""
    check_bench(data)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _number(where: str, value: Any, nullable: bool) -> None:
    if value is None:
        if not nullable:
            raise BenchFormatError(f"{where} is null but must be a number")
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BenchFormatError(f"{where} must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise BenchFormatError(f"{where} must be finite, got {value}")


def _percentile_block(where: str, block: Any, nullable: bool) -> None:
    if not isinstance(block, Mapping):
        raise BenchFormatError(f"{where} must be an object with p50 and p99")
    for key in PERCENTILE_KEYS:
        if key not in block:
            raise BenchFormatError(f"{where} lacks {key!r}")
        _number(f"{where}.{key}", block[key], nullable)


def check_quality_entry(where: str, entry: Any) -> None:
    """One planner's quality numbers: every key, finite, rates in [0, 1], counts >= 0."""
    if not isinstance(entry, Mapping):
        raise BenchFormatError(f"{where} must be an object")
    for key in QUALITY_KEYS:
        if key not in entry:
            raise BenchFormatError(f"{where} lacks {key!r}")
        _number(f"{where}.{key}", entry[key], key in NULLABLE_QUALITY_KEYS)
    for key in QUALITY_RATES:
        if entry[key] is not None and not 0.0 <= entry[key] <= 1.0:
            raise BenchFormatError(f"{where}.{key} = {entry[key]} is not in [0, 1]")
    for key in QUALITY_COUNTS:
        n = entry.get(key)
        if not isinstance(n, int) or isinstance(n, bool) or n < (1 if key == "n_runs" else 0):
            raise BenchFormatError(f"{where}.{key} must be a "
                                   f"{'positive' if key == 'n_runs' else 'non-negative'} "
                                   f"integer, got {n!r}")


def _check_mode(name: str, block: Any, notes: list[str]) -> None:
    where = f"modes.{name}"
    if not isinstance(block, Mapping):
        raise BenchFormatError(f"{where} must be an object")
    for key in ("available", "ran", "detail", "quality", "quality_by_family"):
        if key not in block:
            raise BenchFormatError(f"{where} lacks {key!r}")
    quality = block["quality"]
    if not isinstance(quality, Mapping):
        raise BenchFormatError(f"{where}.quality must be an object keyed by planner")
    if not block["ran"]:
        if quality:
            raise BenchFormatError(f"{where} did not run but has quality numbers")
        if not any(f"mode {name}" in n for n in notes):
            raise BenchFormatError(f"{where} did not run and no note says why")
        return
    if not quality:
        raise BenchFormatError(f"{where} ran but has no quality numbers")
    for planner, entry in quality.items():
        check_quality_entry(f"{where}.quality.{planner}", entry)
    for family, per in block["quality_by_family"].items():
        for planner, entry in per.items():
            check_quality_entry(f"{where}.quality_by_family.{family}.{planner}", entry)


def check_bench(data: Mapping[str, Any]) -> None:
    """Raise ``BenchFormatError`` unless ``data`` has the documented layout.

    Numbers must be finite; the latency, jitter and RSS fields may be ``null`` (the daemon
    could not be measured) only if a note starting ``latency`` says why; the compute
    blocks only with a note starting ``compute``. The exact mode must have run; a mode
    that did not run must say why in ``notes``.
    """
    for key in TOP_KEYS:
        if key not in data:
            raise BenchFormatError(f"bench.json lacks the top-level key {key!r}")
    notes = data["notes"]
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        raise BenchFormatError("notes must be a list of strings")
    null_compute = any(n.startswith("compute") for n in notes)
    null_latency = any(n.startswith("latency") for n in notes)
    modes = data["modes"]
    if not isinstance(modes, Mapping) or set(modes) != set(MODE_NAMES):
        raise BenchFormatError(f"modes must be an object with exactly {', '.join(MODE_NAMES)}")
    for name in MODE_NAMES:
        _check_mode(name, modes[name], notes)
    if not modes["exact"]["ran"]:
        raise BenchFormatError("modes.exact must have run")
    compute = data["compute"]
    if not isinstance(compute, Mapping):
        raise BenchFormatError("compute must be an object")
    for prefix, block in (("compute", compute), ("compute.naive", compute.get("naive"))):
        if not isinstance(block, Mapping):
            raise BenchFormatError(f"{prefix} must be an object")
        ticks = block.get("tick_us")
        if not isinstance(ticks, Mapping):
            raise BenchFormatError(f"{prefix}.tick_us must be an object keyed by obstacle count")
        for size in TICK_SIZES:
            if size not in ticks:
                raise BenchFormatError(f"{prefix}.tick_us lacks {size!r}")
            _percentile_block(f"{prefix}.tick_us.{size}", ticks[size], null_compute)
        for key in ("kf_update_us", "decode_us"):
            if key not in block:
                raise BenchFormatError(f"{prefix} lacks {key!r}")
            _percentile_block(f"{prefix}.{key}", block[key], null_compute)
    ratio = compute.get("ratio_p50")
    if not isinstance(ratio, Mapping) or not isinstance(ratio.get("tick"), Mapping):
        raise BenchFormatError("compute.ratio_p50 must be an object with tick, kf_update, "
                               "decode")
    for size in TICK_SIZES:
        _number(f"compute.ratio_p50.tick.{size}", ratio["tick"].get(size), null_compute)
    for key in ("kf_update", "decode"):
        _number(f"compute.ratio_p50.{key}", ratio.get(key), null_compute)
    _percentile_block("latency_ms", data["latency_ms"], null_latency)
    _percentile_block("jitter_ms", data["jitter_ms"], null_latency)
    _number("rss_mb", data["rss_mb"], null_latency)
    machine = data["machine"]
    if not isinstance(machine, Mapping):
        raise BenchFormatError("machine must be an object")
    for key in MACHINE_KEYS:
        if key not in machine:
            raise BenchFormatError(f"machine lacks {key!r}")
    if not isinstance(data["config"], Mapping):
        raise BenchFormatError("config must be an object")
    if not isinstance(data["suite"], Mapping) or "families" not in data["suite"]:
        raise BenchFormatError("suite must be an object with families")


# ------------------------------------------------------------------------------ plots

def plot_quality(quality: Mapping[str, Mapping[str, Any]],
                 clearances: Mapping[str, Sequence[float]], out_png: Path) -> None:
    """Bar charts (success rate, clearance p5, final velocity error) and a clearance CDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(quality)
    colors = [f"C{i}" for i in range(len(names))]
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2))
    bars = [("success_rate", "success rate (captured, no collision)", 1.0),
            ("min_clearance_m_p5", "min clearance, 5th percentile (m)", None),
            ("final_velocity_error_m_s_median", "final velocity error, median (m/s, log)",
             None)]
    for ax, (key, title, top) in zip(axes[:3], bars, strict=True):
        if key.startswith("final_velocity"):
            ax.set_yscale("log")
        vals = [quality[n][key] if quality[n][key] is not None else 0.0 for n in names]
        ax.bar(names, vals, color=colors)
        ax.set_title(title, fontsize=10)
        ax.axhline(0.0, color="k", lw=0.6)
        if top is not None:
            ax.set_ylim(0.0, top)
        for i, v in enumerate(vals):
            ax.text(i, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
        ax.tick_params(axis="x", labelrotation=20, labelsize=8)
    ax = axes[3]
    for name, color in zip(names, colors, strict=True):
        arr = np.sort(np.asarray(clearances.get(name, []), dtype=float))
        arr = arr[np.isfinite(arr)]
        if arr.size:
            ax.step(arr, np.arange(1, arr.size + 1) / arr.size, where="post",
                    color=color, label=f"{name} (n={arr.size})")
    ax.axvline(0.0, color="k", lw=0.6, ls="--")
    ax.set_xlabel("minimum clearance over the run (m); < 0 is a collision")
    ax.set_ylabel("fraction of runs")
    ax.set_title("CDF of minimum clearance", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
