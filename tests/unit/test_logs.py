"""Log output: JSON lines (python-json-logger) and journald's ``<N>`` priority prefixes,
which appear only when the stream is the one ``$JOURNAL_STREAM`` names."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from apf_mav.ops.logs import (
    JsonLineFormatter,
    TextFormatter,
    journal_priority,
    stream_is_journal,
)

pytestmark = pytest.mark.unit


def _record(level: int, msg: str, **extra: object) -> logging.LogRecord:
    rec = logging.LogRecord("apf_mav.companion.service", level, __file__, 1, msg, None, None)
    for k, v in extra.items():
        setattr(rec, k, v)
    return rec


def test_priorities_follow_syslog() -> None:
    # sd-daemon(3) / syslog(3): 2 crit, 3 err, 4 warning, 6 info, 7 debug
    assert [journal_priority(lv) for lv in (logging.CRITICAL, logging.ERROR,
                                            logging.WARNING, logging.INFO,
                                            logging.DEBUG)] == [2, 3, 4, 6, 7]
    assert journal_priority(logging.WARNING + 5) == 4  # between two: the more severe


def test_json_line_has_the_fields_and_extra() -> None:
    line = JsonLineFormatter().format(_record(logging.WARNING, "goal stale after %s s",
                                              reason="goal_stale"))
    assert "\n" not in line
    obj = json.loads(line)
    assert obj["level"] == "WARNING" and obj["priority"] == 4
    assert obj["logger"] == "apf_mav.companion.service"
    assert obj["message"] == "goal stale after %s s"  # no args given: the text as is
    assert obj["reason"] == "goal_stale"
    assert obj["ts"][:2] == "20" and "T" in obj["ts"]


def test_journal_prefix_on_every_line() -> None:
    try:
        raise ValueError("boom")
    except ValueError:
        rec = _record(logging.ERROR, "tick failed")
        rec.exc_info = sys.exc_info()
    text = TextFormatter(journal=True).format(rec)
    lines = text.splitlines()
    assert len(lines) > 2 and all(line.startswith("<3>") for line in lines)
    js = JsonLineFormatter(journal=True).format(rec)
    assert js.startswith("<3>{") and json.loads(js[3:])["exc_info"].endswith("ValueError: boom")
    assert not TextFormatter().format(_record(logging.INFO, "x")).startswith("<")


def test_stream_is_journal_matches_device_and_inode(tmp_path: Path) -> None:
    path = tmp_path / "stream"
    with open(path, "w") as fh, open(tmp_path / "other", "w") as other:
        st = os.fstat(fh.fileno())
        env = {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}
        assert stream_is_journal(fh, env)
        assert not stream_is_journal(other, env)  # redirected elsewhere: no prefix
        assert not stream_is_journal(fh, {})
        assert not stream_is_journal(fh, {"JOURNAL_STREAM": "garbage"})


def test_cli_json_logs_on_stdout_with_prefix_under_the_journal(tmp_path: Path) -> None:
    """``apf-mav --log-format json`` with stdout connected to what $JOURNAL_STREAM names
    (as systemd does): every log line is ``<N>`` + one JSON object."""
    out = tmp_path / "stdout"
    code = ("import logging, sys; from apf_mav.ops.logs import setup_logging; "
            "setup_logging(0, False, 'json'); logging.getLogger('apf_mav.x').warning('hello')")
    with open(out, "w") as fh:
        st = os.fstat(fh.fileno())
        env = dict(os.environ, JOURNAL_STREAM=f"{st.st_dev}:{st.st_ino}")
        subprocess.run([sys.executable, "-c", code], stdout=fh, env=env, check=True,
                       timeout=60)
    line = out.read_text().strip()
    assert line.startswith("<4>")
    assert json.loads(line[3:])["message"] == "hello"
