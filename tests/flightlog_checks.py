"""Checks on a flight-log file from outside the product: the ``mcap`` package's own
indexed reader, the channels' JSON Schemas (validated with ``jsonschema``, and within what
Foxglove's JSON Schema reader accepts), and a PNG's header."""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
from mcap.reader import make_reader

Messages = dict[str, list[tuple[int, dict[str, Any]]]]


def foxglove_problems(schema: dict[str, Any], where: str = "") -> list[str]:
    """What Foxglove's JSON Schema reader (mcap-support ``parseJsonSchema``) would refuse:
    every object has ``type: object`` and ``properties``; each field has one ``type`` out
    of boolean, string, number, integer, object, array (or a ``oneOf`` of number consts);
    array items are not arrays."""
    out = []
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return [f"{where or 'root'}: not an object with properties"]
    for name, field in schema["properties"].items():
        path = f"{where}.{name}"
        if "oneOf" in field:
            if not all(isinstance(a.get("const"), int) for a in field["oneOf"]):
                out.append(f"{path}: oneOf of non-numbers")
            continue
        kind = field.get("type")
        if kind == "object":
            out += foxglove_problems(field, path)
        elif kind == "array":
            items = field.get("items", {})
            if items.get("type") == "object":
                out += foxglove_problems(items, path + "[]")
            elif items.get("type") not in ("boolean", "string", "number", "integer"):
                out.append(f"{path}[]: item type {items.get('type')!r}")
        elif kind not in ("boolean", "string", "number", "integer"):
            out.append(f"{path}: type {kind!r}")
    return out


def _without_nulls(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_nulls(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_without_nulls(v) for v in value]
    return value


def read_back(path: Path) -> Messages:
    """Every message by topic, through ``mcap.reader.make_reader`` (the summary and chunk
    indexes), each checked against its channel's schema."""
    out: Messages = defaultdict(list)
    validators: dict[int, Any] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes, "no summary / chunk index"
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        for sid, schema in summary.schemas.items():
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            assert doc["title"] == schema.name
            assert foxglove_problems(doc) == [], (schema.name, foxglove_problems(doc))
            validators[sid] = jsonschema.Draft202012Validator(doc)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema is not None
            data = json.loads(message.data)
            validators[schema.id].validate(_without_nulls(data))
            out[channel.topic].append((message.log_time, data))
        stats = summary.statistics
        assert stats is not None
        assert stats.message_count == sum(len(v) for v in out.values())
    return out


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's signature and IHDR chunk; AssertionError otherwise."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert head[12:16] == b"IHDR"
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)
