"""``bench.json`` as markdown tables: quality per mode and family, compute, latency."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

_QUALITY_COLUMNS = (
    ("success_rate", "success", "pct"),
    ("collision_rate", "collision", "pct"),
    ("assumed_collision_rate", "collision, assumptions hold", "pct"),
    ("min_clearance_m_median", "clearance med (m)", ".2f"),
    ("min_clearance_m_p5", "clearance p5 (m)", ".2f"),
    ("time_to_capture_s_median", "capture time med (s)", ".1f"),
    ("final_velocity_error_m_s_median", "final vel err (m/s)", ".3f"),
    ("final_acceleration_error_m_s2_median", "final acc err (m/s²)", ".3f"),
    ("path_length_m_median", "path (m)", ".1f"),
    ("control_effort_median", "effort (m²/s³)", ".1f"),
    ("n_runs", "runs", "d"),
)


def _fmt(value: Any, kind: str) -> str:
    if value is None:
        return "–"
    if kind == "pct":
        return f"{100.0 * float(value):.1f} %"
    if kind == "d":
        return str(int(value))
    return format(float(value), kind)


def quality_table(quality: Mapping[str, Mapping[str, Any]]) -> str:
    """One row per planner, the issue's metrics as columns."""
    head = "| planner | " + " | ".join(c[1] for c in _QUALITY_COLUMNS) + " |"
    rule = "| --- |" + " ---: |" * len(_QUALITY_COLUMNS)
    rows = [f"| `{name}` | " + " | ".join(_fmt(entry.get(k), kind)
                                         for k, _, kind in _QUALITY_COLUMNS) + " |"
            for name, entry in quality.items()]
    return "\n".join([head, rule, *rows])


def _pct0(x: Any) -> str:
    return "–" if x is None else f"{100.0 * float(x):.0f} %"


def family_table(by_family: Mapping[str, Mapping[str, Mapping[str, Any]]],
                 families: Mapping[str, Mapping[str, Any]]) -> str:
    """Success / collision per family and planner; the first column says how many of the
    family's scenarios lie inside the safety filter's assumptions."""
    planners = list(dict.fromkeys(p for per in by_family.values() for p in per))
    head = ("| family (scenarios; inside the filter's assumptions) | "
            + " | ".join(f"`{p}`" for p in planners) + " |")
    rule = "| --- |" + " ---: |" * len(planners)
    rows = []
    for fam, per in by_family.items():
        lab = families.get(fam, {})
        broken = [k for k, n in lab.get("violations", {}).items() if n]
        inside = f"{lab.get('assumptions_hold', '?')}"
        if broken:
            inside += f", breaks: {', '.join(broken)}"
        cells = [f"{_pct0(per[p]['success_rate'])} / {_pct0(per[p]['collision_rate'])}"
                 if p in per else "–" for p in planners]
        rows.append(f"| {fam} ({lab.get('scenarios', '?')}; {inside}) | "
                    + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def _pq(block: Mapping[str, Any] | None, kind: str = ".1f") -> tuple[str, str]:
    if not block:
        return "–", "–"
    return _fmt(block.get("p50"), kind), _fmt(block.get("p99"), kind)


def compute_table(compute: Mapping[str, Any]) -> str:
    """Tick cost per obstacle count, the Kalman update and the decode, p50 / p99 (µs),
    beside the naive yardstick measured in the same run and the p50 ratio."""
    naive = compute.get("naive", {})
    ratio = compute.get("ratio_p50", {})
    lines = ["| what | p50 (µs) | p99 (µs) | naive p50 (µs) | naive p99 (µs) | ratio p50 |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for size, block in compute.get("tick_us", {}).items():
        p50, p99 = _pq(block)
        n50, n99 = _pq(naive.get("tick_us", {}).get(size))
        r = ratio.get("tick", {}).get(size)
        lines.append(f"| full tick, {size} obstacle{'s' if size != '1' else ''} "
                     f"| {p50} | {p99} | {n50} | {n99} | {_fmt(r, '.2f')} |")
    if compute.get("subgoal_tick_us") is not None:
        p50, p99 = _pq(compute.get("subgoal_tick_us"))
        lines.append(f"| planner step with the subgoal search, 10 obstacles (2-D) | {p50} | "
                     f"{p99} | – | – | – |")
    for size, block in (compute.get("safety_filter_us") or {}).items():
        p50, p99 = _pq(block)
        lines.append(f"| safety filter alone, {size} obstacles (2 near, modified) | {p50} | {p99} "
                     "| – | – | – |")
    for key, label in (("kf_update_us", "Kalman predict + update, one track"),
                       ("decode_us", "decode + validate, one track message")):
        p50, p99 = _pq(compute.get(key))
        n50, n99 = _pq(naive.get(key))
        r = ratio.get(key.removesuffix("_us"))
        lines.append(f"| {label} | {p50} | {p99} | {n50} | {n99} | {_fmt(r, '.2f')} |")
    return "\n".join(lines)


def latency_table(data: Mapping[str, Any]) -> str:
    """Daemon latency, loop jitter, memory, start-up, ingest and flood."""
    lat50, lat99 = _pq(data.get("latency_ms"), ".2f")
    jit50, jit99 = _pq(data.get("jitter_ms"), ".2f")
    rss = data.get("rss_mb")
    detail = data.get("latency_detail") or {}
    start = detail.get("startup") or {}
    first = start.get("first_heartbeat_s") or {}
    load = detail.get("load") or {}
    ing, fl = load.get("ingest") or {}, load.get("flood") or {}
    return "\n".join([
        "| what | p50 | p99 |", "| --- | ---: | ---: |",
        f"| track publish (Zenoh) → setpoint (MAVLink), ms | {lat50} | {lat99} |",
        f"| loop period jitter at 50 Hz, ms | {jit50} | {jit99} |",
        f"| daemon resident memory, MB | {_fmt(rss, '.1f')} | |",
        f"| start to first heartbeat, s | {_fmt(first.get('p50'), '.2f')} | |",
        f"| daemon resident memory at start (idle), MB | "
        f"{_fmt(start.get('rss_idle_mb'), '.1f')} | |",
        f"| ingest through Zenoh, 1000 ids, tracks/s accepted "
        f"(deadline misses) | {_fmt(ing.get('accepted_tracks_per_s'), '.0f')} "
        f"({ing.get('deadline_misses', '–')}) | |",
        f"| flood of {_fmt(fl.get('offered_per_s'), '.0f')} samples/s: loop Hz (min), "
        f"setpoints/s, largest gap ms | {_fmt(fl.get('loop_hz_min'), '.1f')}, "
        f"{_fmt(fl.get('setpoints_per_s'), '.1f')}, {_fmt(fl.get('max_gap_ms'), '.1f')} | |",
        f"| flood: every sample counted; RSS before → after, MB | "
        f"{fl.get('accounted', '–')}; {_fmt(fl.get('rss_before_mb'), '.1f')} → "
        f"{_fmt(fl.get('rss_after_mb'), '.1f')} | |",
    ])


def machine_line(machine: Mapping[str, Any]) -> str:
    return (f"{machine.get('cpu_model')}, {machine.get('cores')} cores, Python "
            f"{machine.get('python')}, numpy {machine.get('numpy')}, {machine.get('date')}")


def modes_section(data: Mapping[str, Any]) -> list[str]:
    """For each mode: its planner table and family table, or why it did not run."""
    cfg = data.get("config", {})
    families = data.get("suite", {}).get("families", {})
    parts: list[str] = []
    for name, block in data.get("modes", {}).items():
        if not block.get("ran"):
            parts += [f"Mode {name}: not run ({block.get('detail')}).", ""]
            continue
        parts += [f"Mode {name} ({block.get('detail')}); {cfg.get('scenarios')} scenarios, "
                  f"seed {cfg.get('seed')}:", "", quality_table(block["quality"]), "",
                  f"Mode {name}, success / collision by family:", "",
                  family_table(block["quality_by_family"], families), ""]
    return parts


def render_table(data: Mapping[str, Any]) -> str:
    """Every table and the machine line, markdown."""
    parts = [*modes_section(data), "Compute:", "", compute_table(data["compute"]), "",
             "Daemon:", "", latency_table(data), "",
             f"Machine: {machine_line(data.get('machine', {}))}"]
    notes = data.get("notes") or []
    if notes:
        parts += ["", "Notes:", *[f"- {n}" for n in notes]]
    return "\n".join(parts)
