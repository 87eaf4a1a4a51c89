"""Coverage-guided fuzzing of the two network parsers with atheris (not run by pytest).

The first input byte picks the target: even -> ``codec.decode``, odd -> ``parse_command``
(the rest of the input is the payload). A target "crashes" when it raises, when a
``Decoded`` is not exactly one of (measurement, reason), when the decoder reports its
own internal error, when an accepted measurement is outside the physical bounds, or when
``parse_command`` returns something that is not a command word.

    pip install atheris
    nice -n 19 python tests/fuzz/atheris_inputs.py -max_total_time=1800 CORPUS_DIR

The bounded-time CI version of the same properties is tests/property/test_fuzz_inputs.py.
"""

from __future__ import annotations

import sys

import atheris
import numpy as np

with atheris.instrument_imports(include=["apf_mav"]):
    from apf_mav.companion.commands import parse_command
    from apf_mav.companion.engagement import COMMANDS
    from apf_mav.estimation import bounds
    from apf_mav.io.codec import decode

NOW = 1_800_000_000.0
COUNT = [0]


def check_decoded(payload: bytes) -> None:
    out = decode(payload, NOW, source_key="apf/world/obstacles/fuzz")
    if not out:
        raise AssertionError("decode returned nothing")
    for d in out:
        if (d.measurement is None) == (d.reason is None):
            raise AssertionError(f"measurement xor reason violated: {d}")
        if d.reason is not None and d.reason.startswith("decoder error"):
            raise AssertionError(d.reason)
        m = d.measurement
        if m is not None:
            if not (np.isfinite(m.pos_ned_m).all()
                    and np.abs(m.pos_ned_m).max() <= bounds.MAX_ABS_POSITION_M):
                raise AssertionError(f"position out of bounds: {m.pos_ned_m}")
            if not bounds.MIN_STAMP_S <= m.stamp_s <= bounds.MAX_STAMP_S:
                raise AssertionError(f"stamp out of bounds: {m.stamp_s}")


def one_input(data: bytes) -> None:
    COUNT[0] += 1
    if not data:
        return
    selector, payload = data[0], data[1:]
    if selector % 2 == 0:
        check_decoded(payload)
    else:
        word = parse_command(payload)
        if word is not None and word not in COMMANDS:
            raise AssertionError(f"parse_command returned {word!r}")


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    try:
        atheris.Fuzz()
    finally:
        print(f"executed {COUNT[0]} inputs", flush=True)


if __name__ == "__main__":
    main()
