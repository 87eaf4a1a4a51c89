"""A flood of valid obstacle tracks over Zenoh, from a process of its own.

``python -m apf_mav.bench.flood --connect tcp/127.0.0.1:PORT --rate 21700 --seconds 10``
publishes ``--ids`` obstacle tracks (track message v1, one key per id under
``<prefix>/world/obstacles/``, or ``--batch`` tracks per ``{"tracks": [...]}`` sample on
``--ids / --batch`` keys) at ``--rate`` tracks per second for ``--seconds``, each
stamped with the time it is sent, standing on circles 150-250 m from the origin (valid,
far from the vehicle). Congestion control is BLOCK: no sample is dropped on the sending
side, so what the receiver counts must add up to what this process sent. When done it
prints one JSON line: ``{"tracks": N, "samples": S, "seconds": T, "rate": R}``.

Used by the hostile-input test of issue 12 item 7 (``tests/e2e/test_flood.py``) and by
``apf-mav bench`` for the ingest rate through Zenoh (issue 13 item 6).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from typing import Any


def _tracks(ids: int) -> list[dict[str, Any]]:
    out = []
    for i in range(ids):
        r = 150.0 + 100.0 * (i % 97) / 97.0
        a = 2.0 * math.pi * i / ids
        out.append({"schema": "apf-mav/track/1", "id": f"f{i}", "role": "obstacle",
                    "stamp": 0.0, "frame": "local_ned",
                    "position": [r * math.cos(a), r * math.sin(a), -10.0],
                    "position_std": 0.2})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m apf_mav.bench.flood")
    parser.add_argument("--connect", action="append", required=True)
    parser.add_argument("--prefix", default="apf")
    parser.add_argument("--rate", type=float, required=True, help="tracks per second")
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--ids", type=int, default=500)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--wait-matched", type=float, default=10.0,
                        help="seconds to wait for a subscriber before sending")
    args = parser.parse_args(argv)

    import zenoh

    from apf_mav.io.zenoh_io import loopback_settings, to_zenoh_config

    settings = loopback_settings(connect=args.connect, prefix=args.prefix)
    batch = max(1, args.batch)
    n_keys = max(1, args.ids // batch)
    with zenoh.open(to_zenoh_config(settings)) as session:
        pubs = [session.declare_publisher(
            f"{args.prefix}/world/obstacles/flood{k}",
            congestion_control=zenoh.CongestionControl.BLOCK) for k in range(n_keys)]
        matched = threading.Event()
        listener = pubs[0].declare_matching_listener(
            lambda status: matched.set() if status.matching else None)
        matched.wait(args.wait_matched)
        listener.undeclare()
        base = _tracks(n_keys * batch)
        sent = samples = 0
        t0 = time.monotonic()
        end = t0 + args.seconds
        k = 0
        while True:
            now = time.monotonic()
            if now >= end:
                break
            due = int((now - t0) * args.rate)
            while sent < due:
                key = k % n_keys
                stamp = time.time()
                group = base[key * batch:(key + 1) * batch]
                for tr in group:
                    tr["stamp"] = stamp
                payload = json.dumps(group[0] if batch == 1 else {"tracks": group},
                                     separators=(",", ":")).encode()
                pubs[key].put(payload)
                sent += len(group)
                samples += 1
                k += 1
            time.sleep(0.0005)
        elapsed = time.monotonic() - t0
        time.sleep(0.5)  # let the transport flush what was put before the session closes
        for p in pubs:
            p.undeclare()
    print(json.dumps({"tracks": sent, "samples": samples, "seconds": elapsed,
                      "rate": sent / elapsed}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
