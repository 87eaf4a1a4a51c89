"""Strict parsing of untrusted JSON: size and nesting depth bounded *before* parsing.

Python's ``json`` parser recurses once per nesting level, so a payload of a few
kilobytes of ``[`` raises ``RecursionError`` (or worse, runs close to the interpreter's
stack limit) inside ``json.loads``. :func:`bounds_problem` refuses such a payload from its
bytes alone: it measures the bracket depth outside JSON strings, vectorised with numpy,
in time linear in the payload (no regular expression that could backtrack).

Fast path (issue 13 item 6: parsing was most of a track's decode cost): a payload without
a backslash is parsed by ``orjson`` (strict RFC 8259: it refuses NaN/Infinity, invalid
UTF-8, numbers overflowing to infinity, trailing garbage) and accepted only if it has no
duplicate keys, which ``orjson`` does not check: without backslashes every ``"`` opens or
closes a string, so the colons outside strings are exactly the object members written,
and the parsed objects must hold as many. The parsed tree is also checked for the
nesting depth (the same depth the bytes have) and for floats of 2^63 or more (orjson
makes an integer beyond 64 bits a float). Anything else (a backslash, too deep, such a
float, a payload ``orjson`` refuses, a duplicate) takes the standard library's strict
path below, which gives the precise reason; the two accept exactly the same payloads with
the same values.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import orjson

_QUOTE, _BACKSLASH = ord('"'), ord("\\")
_OPEN = (ord("["), ord("{"))
_CLOSE = (ord("]"), ord("}"))


def nesting_depth(payload: bytes) -> int:
    """The deepest bracket nesting of ``payload`` outside JSON strings.

    A quote preceded by an odd run of backslashes is escaped (inside a string); brackets
    between an opening and a closing quote do not count. For invalid JSON the answer is
    still an upper bound of what ``json.loads`` would recurse into before failing.
    """
    b = np.frombuffer(payload, dtype=np.uint8)
    idx = np.arange(b.size)
    backslash = b == _BACKSLASH
    # index of the last non-backslash at or before each position
    last_plain = np.maximum.accumulate(np.where(backslash, -1, idx))
    run_before = np.zeros(b.size, dtype=np.int64)
    run_before[1:] = idx[:-1] - last_plain[:-1]  # backslashes right before position i
    quote = (b == _QUOTE) & (run_before % 2 == 0)
    in_string = (np.cumsum(quote) % 2 == 1) & ~quote
    opens = ((b == _OPEN[0]) | (b == _OPEN[1])) & ~in_string
    closes = ((b == _CLOSE[0]) | (b == _CLOSE[1])) & ~in_string
    depth = np.cumsum(opens.astype(np.int64) - closes.astype(np.int64))
    return int(depth.max(initial=0))


def bounds_problem(payload: bytes, max_bytes: int, max_depth: int) -> str | None:
    """Why ``payload`` must not be handed to a JSON parser, or ``None`` if it may be.

    Checks, cheapest first: the type (bytes-like), the size (``max_bytes``), the nesting
    depth (``max_depth`` brackets, counted outside strings). Never raises.
    """
    if not isinstance(payload, bytes | bytearray | memoryview):
        return f"payload must be bytes, got {type(payload).__name__}"
    size = len(payload)
    if size > max_bytes:
        return f"payload of {size} bytes exceeds the limit of {max_bytes} bytes"
    data = bytes(payload)
    # fast path: fewer brackets than the limit cannot nest deeper than it
    if data.count(b"[") + data.count(b"{") <= max_depth:
        return None
    depth = nesting_depth(data)
    if depth > max_depth:
        return f"invalid JSON: nested {depth} levels deep (limit {max_depth})"
    return None


class StrictJsonError(ValueError):
    """Why a payload is not strict JSON (the message is the reason, for counting/logging)."""


def _parse_constant(name: str) -> float:
    raise StrictJsonError(f"invalid JSON: non-finite number {name} (NaN and Infinity are "
                          "not allowed)")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen: set[str] = set()
        for k, _ in pairs:
            if k in seen:
                raise StrictJsonError(f"invalid JSON: duplicate field {k[:40]!r}")
            seen.add(k)
    return obj


# one decoder, built once (json.loads with hooks builds a new one per call)
_DECODER = json.JSONDecoder(parse_constant=_parse_constant, object_pairs_hook=_no_duplicates)


_CONTAINERS = (dict, list)
#: orjson turns an integer literal beyond 64 bits into a float at least this large
_BIG = 2.0 ** 63


def _scan(obj: Any, depth: int, max_depth: int) -> int:
    """The object members (key: value pairs) the parsed container ``obj`` holds, or -1
    when the fast path must not accept it: nested deeper than ``max_depth`` (the same
    depth :func:`nesting_depth` measures on the bytes), or a float of magnitude 2^63 or
    more (it may have been an integer orjson did not keep exact; the strict path
    decides). Recursion as deep as ``max_depth``, no deeper."""
    if depth > max_depth:
        return -1
    if type(obj) is dict:
        n = len(obj)
        values = obj.values()
    else:
        n = 0
        values = obj
    for x in values:
        t = type(x)
        if t is float:
            if not -_BIG < x < _BIG:
                return -1
        elif t is list and depth < max_depth:  # a list of numbers, the usual case: inline
            for y in x:
                u = type(y)
                if u is float:
                    if not -_BIG < y < _BIG:
                        return -1
                elif u is dict or u is list:
                    k = _scan(y, depth + 2, max_depth)
                    if k < 0:
                        return -1
                    n += k
        elif t is dict or t is list:
            k = _scan(x, depth + 1, max_depth)
            if k < 0:
                return -1
            n += k
    return n


def _fast(data: bytes, max_depth: int) -> Any:
    """The parsed document if the fast path may accept it, else ``_SLOW``."""
    if b"\\" in data:
        return _SLOW
    try:
        obj = orjson.loads(data)
    except orjson.JSONDecodeError:
        return _SLOW
    t = type(obj)
    if t is not dict and t is not list:  # a scalar document has no keys
        return obj if t is not float or -_BIG < obj < _BIG else _SLOW
    members = _scan(obj, 1, max_depth)
    if members < 0:
        return _SLOW
    colons = data.count(b":")
    if colons != members:
        # colons inside strings do not count (no backslash: every quote toggles a string)
        colons = sum(seg.count(b":") for seg in data.split(b'"')[::2])
        if colons != members:
            return _SLOW  # a duplicate key: the strict path names it
    return obj


_SLOW = object()


def loads_strict(payload: bytes, max_bytes: int, max_depth: int) -> Any:
    """Parse untrusted JSON bytes, raising only :class:`StrictJsonError` with a reason.

    Refused: not bytes, over ``max_bytes``, nested deeper than ``max_depth`` (all before
    parsing), empty, not UTF-8, invalid JSON, the literals NaN/Infinity, integer literals
    Python refuses (over 4300 digits), duplicate keys in an object. A number literal
    too large for a float (``1e400``) parses as ``inf``: the caller's range check on
    every number it uses refuses it (the codec's does).
    """
    if isinstance(payload, bytes) and len(payload) <= max_bytes:
        obj = _fast(payload, max_depth)  # orjson bounds its own recursion (1024 levels)
        if obj is not _SLOW:
            return obj
    problem = bounds_problem(payload, max_bytes, max_depth)
    if problem is not None:
        raise StrictJsonError(problem)
    data = bytes(payload)
    if not data.strip():
        raise StrictJsonError("empty payload")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StrictJsonError(f"payload is not valid UTF-8 (byte 0x{data[exc.start]:02x} at "
                              f"position {exc.start})") from None
    try:
        return _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        raise StrictJsonError(f"invalid JSON: {exc.msg} at line {exc.lineno} column "
                              f"{exc.colno}") from None
    except StrictJsonError:
        raise
    except RecursionError:  # unreachable below max_depth; kept as a backstop
        raise StrictJsonError("invalid JSON: nested too deeply") from None
    except ValueError:  # Python refuses integer literals of more than 4300 digits
        raise StrictJsonError("invalid JSON: integer literal too long") from None
