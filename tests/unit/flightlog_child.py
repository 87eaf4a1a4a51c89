"""The disk-full test's child: flies the offline chain (the daemon's own loop) with the
flight log on, under a file size limit (RLIMIT_FSIZE; CPython ignores SIGXFSZ, so a write
past it fails with EFBIG, as a full disk's fails with ENOSPC). Prints one JSON line: the
chain's exit code, whether it flew, the ticks, what the log wrote and why it stopped, and
how many error lines the log printed.

Usage: python flightlog_child.py LOG_DIR LIMIT_BYTES
"""

from __future__ import annotations

import json
import logging
import resource
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/

from offline import companion_cfg, make_chain, scenario

from apf_mav.companion.engagement import State
from apf_mav.companion.record import Tee
from apf_mav.companion.sections import LogSection
from apf_mav.log.writer import FlightLog


class Count(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.n = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.n += 1


def main(argv: list[str]) -> int:
    folder, limit = Path(argv[1]), int(argv[2])
    errors = Count()
    logging.getLogger("apf_mav.log").addHandler(errors)
    cfg = companion_cfg()
    chain = make_chain(cfg, scenario(goal=(7.0, 1.0), goal_vel=(0.2, 0.0)), duration_s=30.0)
    # small chunks (max_file / 16), so the file grows through the run
    flog = FlightLog(cfg, settings=LogSection(dir=folder, max_file_mb=0.5, min_free_mb=0.0,
                                              queue_ticks=100_000))
    chain.companion.recorder = Tee(chain.recorder, flog)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    result = chain.run()
    stats = flog.close(timeout_s=60.0)
    states = {r.outputs.decision.state for r in result.records}
    print(json.dumps({"exit_code": result.exit_code, "ticks": len(result.records),
                      "captured_states": {State.ENGAGED, State.STOPPED} <= states,
                      "written": stats.written, "disabled": stats.disabled,
                      "errors": errors.n}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
