"""``apf-mav run`` on a wall clock that steps on SIGUSR1, as NTP or an operator steps a
machine's clock: ``python stepped_clock_run.py STEP_S CONFIG``. ``time.time`` moves by
``STEP_S`` at each signal; ``time.monotonic`` does not (as on a real machine). The test
steps its own world's clock at the same moment: both processes see the same step."""

from __future__ import annotations

import signal
import sys
import time
from types import FrameType

_real_time = time.time
_offset = [0.0]


def _stepped() -> float:
    return _real_time() + _offset[0]


def _step(signum: int, frame: FrameType | None) -> None:
    _offset[0] += float(sys.argv[1])


time.time = _stepped
signal.signal(signal.SIGUSR1, _step)

from apf_mav.cli import main  # noqa: E402  (after the clock is in place)

sys.exit(main(["run", "--config", sys.argv[2]]))
