"""Recording a tick's inputs and outputs, and replaying the inputs through a fresh tick.

A :class:`Recorder` sits at the tick's seams: :class:`~apf_mav.companion.service.Companion`
hands it every (inputs, outputs) pair right after the tick. Because the tick does no I/O
and reads time only from its inputs, :func:`replay` of recorded inputs through a new
:class:`~apf_mav.companion.tick.Tick` with the same config gives the same outputs, bit for
bit (:func:`setpoint_differences` says where two runs part). A flight log (MCAP) is a
recorder that writes these records to a file.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from apf_mav.companion.config import CompanionConfig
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


def _same(a: SetpointOut | None, b: SetpointOut | None) -> bool:
    if a is None or b is None:
        return a is b
    if (a.acc_ned_m_s2 is None) != (b.acc_ned_m_s2 is None):
        return False
    same_acc = a.acc_ned_m_s2 is None or b.acc_ned_m_s2 is None or np.array_equal(
        a.acc_ned_m_s2, b.acc_ned_m_s2)
    return bool(np.array_equal(a.vel_ned_m_s, b.vel_ned_m_s) and same_acc)


def setpoint_differences(a: Sequence[TickOutputs], b: Sequence[TickOutputs]) -> list[str]:
    """Where two runs differ in what they sent (setpoint bits, commands, state), tick by
    tick; empty when they agree exactly."""
    out = [] if len(a) == len(b) else [f"{len(a)} ticks vs {len(b)}"]
    for k, (x, y) in enumerate(zip(a, b, strict=False)):
        if not _same(x.setpoint, y.setpoint):
            out.append(f"tick {k}: setpoint {x.setpoint} vs {y.setpoint}")
        if x.actions != y.actions or x.decision.state != y.decision.state:
            out.append(f"tick {k}: {x.decision.state} {x.actions} vs "
                       f"{y.decision.state} {y.actions}")
    return out
