"""A companion-like process for the stall test: opens the pymavlink link on
``udpin://127.0.0.1:PORT`` and prints, every 20 ms for SECONDS, one JSON line with
what ``telemetry()`` says (the parent stops and resumes this process with SIGSTOP and
SIGCONT). Exits 0 after SECONDS; 2 if the autopilot was not heard within 15 s.

Usage: python link_stall_child.py PORT SECONDS
"""

from __future__ import annotations

import json
import sys
import threading
import time

from apf_mav.io.mavlink import LinkSettings, connect_link


def main(argv: list[str]) -> int:
    port, seconds = int(argv[1]), float(argv[2])
    tick = threading.Event()
    with connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}")) as link:
        if not link.wait_autopilot(15.0):
            return 2
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            tel = link.telemetry()
            now = time.monotonic()
            st = link.stats
            line = {"now": now, "stale": st.telemetry_stale, "invalid": st.telemetry_invalid,
                    "alive": link.autopilot_alive()}
            if tel is not None:
                line.update(t=tel.time_s, boot=tel.autopilot_time_s, age=tel.position_age_s)
            print(json.dumps(line), flush=True)
            tick.wait(0.02)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
