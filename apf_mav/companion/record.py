"""Recording a tick's inputs and outputs, and replaying the inputs through a fresh tick.

A :class:`Recorder` sits at the tick's seams: :class:`~apf_mav.companion.service.Companion`
hands it every (inputs, outputs) pair right after the tick. Because the tick does no I/O
and reads time only from its inputs, :func:`replay` of recorded inputs through a new
:class:`~apf_mav.companion.tick.Tick` with the same config gives the same outputs, bit for
bit. What a tick *sent* (its state, its MAVLink commands, its setpoint) is a :class:`Sent`;
:func:`sent_differences` says where two runs part, comparing the setpoints' float bits.
:class:`MemoryRecorder` keeps the records in a list; the flight log
(:class:`apf_mav.log.writer.FlightLog`) is a recorder that writes them to MCAP files, and
``apf-mav log replay`` compares a file's logged :class:`Sent` with a replay's.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.engagement import Action
from apf_mav.companion.tick import SetpointOut, Tick, TickInputs, TickOutputs


@dataclass(frozen=True, slots=True)
class TickRecord:
    inputs: TickInputs
    outputs: TickOutputs


class Recorder(Protocol):
    def record(self, inputs: TickInputs, outputs: TickOutputs) -> None: ...


class MemoryRecorder:
    """Keeps every record in a list (``records``)."""

    def __init__(self) -> None:
        self.records: list[TickRecord] = []

    def record(self, inputs: TickInputs, outputs: TickOutputs) -> None:
        self.records.append(TickRecord(inputs, outputs))


def replay(cfg: CompanionConfig, inputs: Iterable[TickInputs]) -> Iterator[TickOutputs]:
    """The outputs of a fresh tick fed ``inputs`` in order."""
    tick = Tick(cfg)
    for inp in inputs:
        yield tick.step(inp)


@dataclass(frozen=True, slots=True)
class Sent:
    """What one tick sent the vehicle: its index, the machine's state, the MAVLink
    commands, the setpoint (None: nothing), whether the stream ended and the heartbeat
    flag (None: no heartbeat due)."""

    index: int
    state: str
    actions: tuple[Action, ...]
    setpoint: SetpointOut | None
    stop_setpoints: bool
    heartbeat_ok: bool | None

    @classmethod
    def of(cls, index: int, out: TickOutputs) -> Sent:
        return cls(index, out.decision.state.value, out.actions, out.setpoint,
                   out.stop_setpoints, out.heartbeat_ok)


def _bits(v: np.ndarray | None) -> bytes | None:
    return None if v is None else np.ascontiguousarray(v, dtype=np.float64).tobytes()


def same_setpoint(a: SetpointOut | None, b: SetpointOut | None) -> bool:
    """Both None, or the same float64 bits in velocity and acceleration (``-0.0`` and
    ``0.0`` differ; no tolerance)."""
    if a is None or b is None:
        return a is b
    return (_bits(a.vel_ned_m_s) == _bits(b.vel_ned_m_s)
            and _bits(a.acc_ned_m_s2) == _bits(b.acc_ned_m_s2))


def _fmt(s: SetpointOut | None) -> str:
    if s is None:
        return "none"
    acc = "none" if s.acc_ned_m_s2 is None else repr(s.acc_ned_m_s2.tolist())
    return f"vel {s.vel_ned_m_s.tolist()!r} acc {acc}"


def sent_difference(x: Sent, y: Sent) -> list[str]:
    """How two ticks' :class:`Sent` differ (empty: identical, setpoint bits included)."""
    k, out = x.index, []
    if x.index != y.index:
        out.append(f"tick {x.index} vs tick {y.index}: the runs are not aligned")
    if not same_setpoint(x.setpoint, y.setpoint):
        out.append(f"tick {k}: setpoint {_fmt(x.setpoint)} vs {_fmt(y.setpoint)}")
    if x.state != y.state or x.actions != y.actions:
        out.append(f"tick {k}: {x.state} {x.actions} vs {y.state} {y.actions}")
    if x.stop_setpoints != y.stop_setpoints or x.heartbeat_ok != y.heartbeat_ok:
        out.append(f"tick {k}: stop {x.stop_setpoints} heartbeat {x.heartbeat_ok} vs stop "
                   f"{y.stop_setpoints} heartbeat {y.heartbeat_ok}")
    return out


def sent_differences(a: Iterable[Sent], b: Iterable[Sent], limit: int = 20) -> list[str]:
    """Where two runs differ in what they sent, tick by tick (the first ``limit``
    differences, then how many more); empty when they agree exactly."""
    found: list[str] = []
    only = {"a": 0, "b": 0}
    for x, y in itertools.zip_longest(a, b):
        if x is None or y is None:
            only["a" if y is None else "b"] += 1
        else:
            found += sent_difference(x, y)
    if only["a"] or only["b"]:
        found.append(f"the first run has {only['a']} ticks more, the second {only['b']}")
    if len(found) > limit:
        return [*found[:limit], f"... and {len(found) - limit} more differences"]
    return found


def setpoint_differences(a: Sequence[TickOutputs], b: Sequence[TickOutputs]) -> list[str]:
    """:func:`sent_differences` of two runs' outputs (tick ``k`` = position ``k``)."""
    return sent_differences((Sent.of(k, o) for k, o in enumerate(a)),
                            (Sent.of(k, o) for k, o in enumerate(b)))


class Tee:
    """A :class:`Recorder` handing every record to each of ``recorders``, in order."""

    def __init__(self, *recorders: Recorder) -> None:
        self.recorders = recorders

    def record(self, inputs: TickInputs, outputs: TickOutputs) -> None:
        for r in self.recorders:
            r.record(inputs, outputs)
