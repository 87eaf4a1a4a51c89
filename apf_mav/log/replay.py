"""``apf-mav log replay``: the logged inputs through a fresh tick, against what was sent.

A run's tick depends on everything before it (the track table, the engagement machine,
the planner's remembered acceleration), so a replay starts at the run's first tick: given
any segment of a run, it replays segments 0 up to that one, with the config logged in the
run's first file. Every tick's state, MAVLink commands, heartbeat flag and setpoint bits
must equal the logged ones. A tick the writer dropped (its queue was full) ends the
replay there: nothing after it can be checked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from apf_mav.companion.record import Sent, sent_difference
from apf_mav.companion.tick import Tick
from apf_mav.log import files
from apf_mav.log.reader import Segment, logged_config, logged_sent, logged_ticks, tick_inputs


@dataclass(slots=True)
class ReplayResult:
    """What a replay found. ``ok``: every tick agreed and none was missing."""

    segments: list[Path]
    ticks: int = 0
    setpoints: int = 0
    commands: int = 0
    differing_ticks: int = 0
    differences: list[str] = field(default_factory=list)
    gap: str | None = None  # why the replay stopped before the end
    notes: list[str] = field(default_factory=list)
    cpu_s: float = 0.0
    logged_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.differing_ticks == 0 and self.gap is None and self.ticks > 0


def replay_log(path: Path, limit: int = 20) -> ReplayResult:
    """Replay ``path``'s run up to the end of ``path`` (see the module docstring).

    Raises
    ------
    ValueError
        A segment before it is missing (:func:`apf_mav.log.files.run_segments`).
    LogFormatError
        A file that is not a flight log or does not decode.
    """
    segments = files.run_segments(path)
    result = ReplayResult(segments)
    tick: Tick | None = None
    expected = 0
    first_wall = last_wall = None
    t0 = time.process_time()
    for p in segments:
        seg = Segment(p)
        for logged in logged_ticks(p, seg):
            if tick is None:
                tick = Tick(logged_config(p, seg))
            if logged.index != expected:
                result.gap = (f"tick {expected} is not in the log (the writer dropped "
                              f"ticks {expected}..{logged.index - 1}, or they were cut): "
                              f"replayed ticks 0..{expected - 1} only")
                break
            inputs = tick_inputs(p, logged)
            mine = Sent.of(logged.index, tick.step(inputs))
            theirs = logged_sent(p, logged)
            diff = sent_difference(theirs, mine)
            if diff:
                result.differing_ticks += 1
                result.differences += diff[: max(0, limit - len(result.differences))]
            result.ticks += 1
            result.setpoints += theirs.setpoint is not None
            result.commands += len(theirs.actions)
            first_wall = inputs.clock.wall_s if first_wall is None else first_wall
            last_wall = inputs.clock.wall_s
            expected += 1
        if seg.error is not None:
            result.notes.append(f"{p.name}: {seg.error}")
        if result.gap is not None:
            break
    result.cpu_s = time.process_time() - t0
    if first_wall is not None and last_wall is not None:
        result.logged_s = last_wall - first_wall
    return result


def report_lines(r: ReplayResult) -> list[str]:
    """The replay's report, one line each."""
    names = ", ".join(p.name for p in r.segments)
    lines = [f"replayed {r.ticks} ticks ({r.setpoints} setpoints, {r.commands} MAVLink "
             f"commands, {r.logged_s:.1f} s logged) from {names} through a fresh tick in "
             f"{r.cpu_s:.2f} s CPU"]
    lines += [f"note: {n}" for n in r.notes]
    if r.ticks == 0:
        lines.append("FAILED: the log holds no tick to replay")
    if r.gap is not None:
        lines.append(f"INCOMPLETE: {r.gap}")
    if r.differing_ticks:
        lines.append(f"DIFFERENT: {r.differing_ticks} of {r.ticks} ticks differ from the "
                     "log (logged vs replayed):")
        lines += [f"  {d}" for d in r.differences]
        if r.differing_ticks > len(r.differences):
            lines.append("  ...")
    elif r.ticks and r.gap is None:
        lines.append("identical: every state, command and setpoint, bit for bit")
    return lines
