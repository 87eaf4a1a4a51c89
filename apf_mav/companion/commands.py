"""Operator commands on ``apf/<vehicle>/command``: a total parser (it never raises).

Accepted forms: the bare word (``engage``) or ``{"command": "engage"}``, with the word one
of ``engage|disengage|hold|land``. Anything else, including bytes that are not UTF-8,
JSON nested deeper than :data:`MAX_DEPTH`, payloads over :data:`MAX_BYTES`, NaN literals
or duplicate keys, is refused with a reason; size and depth are checked on the bytes
before any parsing (:mod:`apf_mav.io.strictjson`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from apf_mav.companion.engagement import COMMANDS
from apf_mav.io.strictjson import StrictJsonError, bounds_problem, loads_strict

MAX_BYTES = 1024   # a command is ~25 bytes
MAX_DEPTH = 2      # {"command": "..."} is depth 1; one more level is allowed and ignored


@dataclass(frozen=True, slots=True)
class ParsedCommand:
    """``command`` is the word when valid (then ``reason`` is None), else None + reason."""

    command: str | None
    reason: str | None


def _refuse(reason: str) -> ParsedCommand:
    return ParsedCommand(None, reason)


def _word(value: Any) -> ParsedCommand:
    if not isinstance(value, str):
        return _refuse(f"command: expected a string, got {type(value).__name__}")
    if value not in COMMANDS:
        return _refuse(f"unknown command {value[:40]!r} (expected {'|'.join(COMMANDS)})")
    return ParsedCommand(value, None)


def decode_command(payload: bytes) -> ParsedCommand:
    """Parse one command payload; never raises (every failure is a reason)."""
    problem = bounds_problem(payload, MAX_BYTES, MAX_DEPTH)
    if problem is not None:
        return _refuse(problem)
    try:
        text = bytes(payload).decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        return _refuse(f"payload is not valid UTF-8 (at position {exc.start})")
    if not text:
        return _refuse("empty command")
    if not text.startswith("{"):
        return _word(text)
    try:
        obj = loads_strict(payload, MAX_BYTES, MAX_DEPTH)  # no NaN, no duplicate keys
    except StrictJsonError as exc:
        return _refuse(str(exc))
    if not isinstance(obj, dict):
        return _refuse("expected a JSON object")
    if "command" not in obj:
        return _refuse("missing field 'command'")
    return _word(obj["command"])


def parse_command(payload: bytes) -> str | None:
    """The command word of ``payload``, or None if it is not a valid command."""
    return decode_command(payload).command
