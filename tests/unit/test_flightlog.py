"""The flight log on the daemon's own tick, offline: what it writes reads back through the
``mcap`` package's reader and Foxglove's schema rules, replays bit for bit, rotates within
its bounds, and a disk that fails takes the log down, never the flight."""

from __future__ import annotations

import itertools
import json
import logging
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from flightlog_checks import read_back
from offline import companion_cfg, make_chain, scenario

from apf_mav.cli import main
from apf_mav.companion.config import ConfigError, config_from_dict
from apf_mav.companion.engagement import Setpoint, State
from apf_mav.companion.record import Tee, TickRecord
from apf_mav.companion.sections import LogSection
from apf_mav.core.planner import Obstacles, Planner, RobotState, TargetState
from apf_mav.log import files
from apf_mav.log.replay import replay_log
from apf_mav.log.writer import FlightLog

# the module's fixture is built once: its tests on one xdist worker
pytestmark = [pytest.mark.unit, pytest.mark.xdist_group("test_flightlog")]

OBSTACLE = {"id": "ball", "motion": "constant_acceleration", "position": [3.0, 3.0],
            "velocity": [0.0, -0.6], "acceleration": [0.0, 0.0],
            "shape": {"type": "sphere", "radius": 0.4}}
CFG = companion_cfg()


def _scenario(duration_s: float = 60.0):  # type: ignore[no-untyped-def]
    return scenario(goal=(7.0, 1.0), goal_vel=(0.2, 0.0), obstacles=[OBSTACLE],
                    duration_s=duration_s)


@pytest.fixture(autouse=True)
def _root_logging() -> Iterator[None]:
    """``apf-mav``'s main() points the root logger at this test's captured stderr; put
    it back afterwards (the log's thread may still write)."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


@pytest.fixture(scope="module")
def records() -> list[TickRecord]:
    result = make_chain(CFG, _scenario(), duration_s=8.0).run()
    assert result.exit_code == 0
    return result.records


def _write(records: list[TickRecord], folder: Path, cfg=CFG, skip: int | None = None,  # type: ignore[no-untyped-def]
           **settings: object) -> FlightLog:
    flog = FlightLog(cfg, settings=LogSection(dir=folder, queue_ticks=100_000,
                                              **settings))  # type: ignore[arg-type]
    for k, r in enumerate(records):
        if k != skip:
            flog.record(r.inputs, r.outputs)
    stats = flog.close(timeout_s=120.0)
    assert stats.disabled is None and stats.current is None
    return flog


def _only(folder: Path) -> Path:
    found = files.log_files(folder)
    assert len(found) == 1, found
    return found[0]


def test_the_log_reads_back_through_the_mcap_reader(records: list[TickRecord],
                                                    tmp_path: Path) -> None:
    flog = _write(records, tmp_path)
    path = _only(tmp_path)
    assert files.parse_name(path) == ("uav1", flog.run_id[:8], 0)
    msgs = read_back(path)  # indexed reader, zstd chunks, every message valid
    ticks = [m for _, m in msgs["/apf/tick"]]
    assert [m["index"] for m in ticks] == list(range(len(records)))
    sent = [r for r in records if r.outputs.setpoint is not None]
    assert len(msgs["/apf/setpoint"]) == len(sent)
    for (t_ns, m), r in zip(msgs["/apf/tick"], records, strict=True):  # log time = wall
        assert abs(t_ns - r.inputs.clock.wall_s * 1e9) < 1.0
        assert m["wall_s"] == r.inputs.clock.wall_s
    # the telemetry and the setpoints are the very floats the tick read and sent
    by_tick = {m["tick"]: m for _, m in msgs["/apf/telemetry"]}
    for r in records:
        tel = r.inputs.telemetry
        assert tel is not None
        logged = by_tick[r.inputs.info.index]["pos_ned_m"]
        assert [logged["x"], logged["y"], logged["z"]] == tel.pos_ned_m.tolist()
    for (_, m), r in zip(msgs["/apf/setpoint"], sent, strict=True):
        assert r.outputs.setpoint is not None
        v = m["vel_ned_m_s"]
        assert [v["x"], v["y"], v["z"]] == r.outputs.setpoint.vel_ned_m_s.tolist()
    # the raw samples: key, payload and receive time of each one drained
    drained = [s for r in records for s in r.inputs.drained.tracks]
    logged_samples = [s for _, m in msgs["/apf/tracks_in"] for s in m["samples"]]
    assert [(s["key"], s["text"].encode(), s["recv_wall_s"]) for s in logged_samples] == drained
    # the field's terms per obstacle: the minimum of the clearances is the field's minimum
    fields_ = [m for _, m in msgs["/apf/field"]]
    flown = [r for r in records if r.outputs.plan is not None]
    assert len(fields_) == len(flown) > 0
    # the world's obstacle appears when it starts (at the engagement): the first ticks
    # plan before its first sample arrives
    unseen = [m for m in fields_ if not m["obstacles"]]
    assert fields_[: len(unseen)] == unseen and len(unseen) < 5
    for m, r in zip(fields_, flown, strict=True):
        assert r.outputs.plan is not None
        if not m["obstacles"]:
            continue
        per = [o["clearance_m"] for o in m["obstacles"]]
        assert [o["id"] for o in m["obstacles"]] == ["ball"]
        assert min(per) == m["min_clearance_m"] == r.outputs.plan.min_clearance_m
        assert [o["active"] for o in m["obstacles"]] == r.outputs.plan.active.tolist()
    assert any(o["active"] for m in fields_ for o in m["obstacles"])  # it did repulse
    # state changes, in order, once each, also as Foxglove log lines
    distinct = [r.outputs.decision.state.value for k, r in enumerate(records)
                if k == 0 or r.outputs.decision.state != records[k - 1].outputs.decision.state]
    assert [m["to"] for _, m in msgs["/apf/state"]] == distinct
    assert [m["message"].split(" -> ")[-1].split(" ")[0] for _, m in msgs["/apf/events"]
            if " -> " in m["message"]] == distinct
    # the scene at scene_hz (10 Hz) of a 20 Hz tick: every other tick
    assert len(msgs["/viz/scene"]) == pytest.approx(len(records) / 2, abs=1)
    assert len(msgs["/viz/robot"]) == len(msgs["/viz/scene"])
    assert msgs["/viz/tf"][0][1]["child_frame_id"] == "ned"


def test_replay_reproduces_every_setpoint_bit_for_bit(records: list[TickRecord], tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    _write(records, tmp_path)
    path = _only(tmp_path)
    assert main(["log", "replay", str(path)]) == 0
    out = capsys.readouterr().out
    assert "identical" in out and f"replayed {len(records)} ticks" in out
    result = replay_log(path)
    assert result.ok and result.ticks == len(records)
    assert result.setpoints == sum(r.outputs.setpoint is not None for r in records)


def test_replay_names_the_first_tick_that_differs(records: list[TickRecord], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # the log says the moving interval was 0.25 s; the flight's was 0.3 s, so each field
    # setpoint v + a dt differs from the first one on (and nothing before it)
    other = companion_cfg(loop={"planner_dt_s": 0.25})
    _write(records, tmp_path, cfg=other)
    assert main(["log", "replay", str(_only(tmp_path))]) == 1
    out = capsys.readouterr().out
    first_field = next(k for k, r in enumerate(records)
                       if r.outputs.decision.setpoint == Setpoint.FIELD)
    assert "DIFFERENT" in out
    assert out.splitlines()[2].strip().startswith(f"tick {first_field}: setpoint")


def test_a_dropped_tick_ends_the_replay_there(records: list[TickRecord], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    k = len(records) // 2
    _write(records, tmp_path, skip=k)
    path = _only(tmp_path)
    result = replay_log(path)
    assert not result.ok and result.ticks == k and result.differing_ticks == 0
    assert main(["log", "replay", str(path)]) == 1
    assert f"tick {k} is not in the log" in capsys.readouterr().out
    assert main(["log", "info", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out)["dropped_ticks"] == [f"{k}..{k}"]


def test_a_file_cut_short_reads_up_to_its_last_chunk(records: list[TickRecord],
                                                     tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    _write(records, tmp_path / "whole", max_file_mb=0.5)  # 31 KB chunks
    whole = _only(tmp_path / "whole")
    cut = tmp_path / whole.name
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])  # power loss
    result = replay_log(cut)
    assert result.ok and 0 < result.ticks < len(records)
    assert any("ends early" in n for n in result.notes)
    assert main(["log", "info", "--json", str(cut)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] is False and info["ticks"] == result.ticks


def test_rotation_keeps_the_count_and_byte_bounds(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    long = make_chain(CFG, _scenario(), duration_s=40.0).run().records
    max_file, max_total = 60_000, 150_000
    bounded = tmp_path / "bounded"
    flog = _write(long, bounded, max_file_mb=max_file / 1e6, max_total_mb=max_total / 1e6,
                  max_files=3, min_free_mb=0.0)
    kept = files.log_files(bounded)
    assert flog.stats.files > 3 + 2  # it rotated well past the bound
    assert len(kept) <= 3
    assert all(p.stat().st_size <= max_file for p in kept)
    assert sum(p.stat().st_size for p in kept) <= max_total
    segments = [files.parse_name(p)[2] for p in kept]  # type: ignore[index]
    assert segments == list(range(flog.stats.files - len(kept), flog.stats.files))
    ticks = [[m["index"] for _, m in read_back(p)["/apf/tick"]] for p in kept]
    for a, b in itertools.pairwise(ticks):  # nothing lost at a rotation
        assert b[0] == a[-1] + 1
    assert ticks[-1][-1] == len(long) - 1
    # the first segments are gone: a replay says so instead of replaying from the middle
    assert main(["log", "replay", str(kept[-1])]) == 2
    assert "segment(s) 0, 1" in capsys.readouterr().err
    # with room for all of them the run replays across every rotation
    roomy = tmp_path / "roomy"
    flog = _write(long, roomy, max_file_mb=max_file / 1e6, min_free_mb=0.0)
    everything = files.log_files(roomy)
    assert len(everything) == flog.stats.files > 3
    result = replay_log(everything[-1])
    assert result.ok and result.ticks == len(long) and len(result.segments) == len(everything)


@pytest.fixture(params=["not_a_directory", "no_free_space"])
def failing(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[dict[str, object]]:
    """Where a disk refuses the log: a path below a regular file, or a disk without the
    free space ``[log] min_free_mb`` asks for."""
    if request.param == "not_a_directory":
        (tmp_path / "file").write_text("x")
        yield {"dir": tmp_path / "file" / "logs", "expect": "Not a directory"}
    else:
        free_mb = shutil.disk_usage(tmp_path).free / 1e6
        yield {"dir": tmp_path / "logs", "min_free_mb": free_mb * 2 + 1,
               "max_total_mb": free_mb * 2 + 2, "expect": "MB free on the disk"}


def test_a_disk_that_refuses_the_log_does_not_stop_the_flight(
        failing: dict[str, object], caplog: pytest.LogCaptureFixture) -> None:
    expect = str(failing.pop("expect"))
    chain = make_chain(CFG, _scenario(), duration_s=4.0)
    flog = FlightLog(CFG, settings=LogSection(**failing))  # type: ignore[arg-type]
    chain.companion.recorder = Tee(chain.recorder, flog)
    with caplog.at_level(logging.ERROR, logger="apf_mav.log"):
        result = chain.run()
        stats = flog.close(timeout_s=30.0)
    states = {r.outputs.decision.state for r in result.records}
    assert result.exit_code == 0 and {State.ENGAGED, State.STOPPED} <= states
    assert stats.disabled is not None and expect in stats.disabled
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "flight log disabled" in errors[0].getMessage()


def test_a_disk_filling_up_mid_flight_disables_only_the_log(tmp_path: Path) -> None:
    """The kernel refuses writes past a file size limit (RLIMIT_FSIZE: EFBIG, as a full
    disk's ENOSPC) in a child process flying the offline chain with the log on."""
    child = Path(__file__).with_name("flightlog_child.py")
    res = subprocess.run([sys.executable, str(child), str(tmp_path), "60000"],
                         capture_output=True, text=True, timeout=240, check=False)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["exit_code"] == 0 and out["captured_states"]
    assert "File too large" in out["disabled"]
    assert 0 < out["written"] < out["ticks"]  # it failed mid-flight, the flight went on
    assert out["errors"] == 1
    path = _only(tmp_path)
    assert path.stat().st_size <= 60_000
    assert main(["log", "info", str(path)]) == 0  # what was written still reads


def test_the_planner_reports_each_obstacles_clearance() -> None:
    """``PlanStep.clearance_m``: surface to surface, by hand (robot radius 0.7 m)."""
    cfg = config_from_dict({"vehicle": {"name": "u"}, "planner": {"vehicle": {
        "robot_radius_m": 0.7}}}, env={})
    planner = Planner(cfg.planner_config, 2)
    obs = Obstacles(np.array([[3.0, 4.0], [-6.0, 8.0]]), np.zeros((2, 2)), np.zeros((2, 2)),
                    np.array([1.0, 2.5]), ids=("a", "b"))
    step = planner.step(RobotState(np.zeros(2), np.zeros(2)),
                        TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2)), obs,
                        0.0, 0.3)
    assert step.clearance_m.tolist() == pytest.approx([5.0 - 1.0 - 0.7, 10.0 - 2.5 - 0.7])
    assert step.min_clearance_m == step.clearance_m.min()


def test_log_config_defaults_and_bounds() -> None:
    lg = LogSection()
    assert lg.enabled and lg.dir is None
    assert lg.resolved_dir({"STATE_DIRECTORY": "/var/lib/apf-mav:/x"}) == Path(
        "/var/lib/apf-mav/flightlogs")
    assert lg.resolved_dir({"XDG_STATE_HOME": "/s"}) == Path("/s/apf-mav/flightlogs")
    assert lg.resolved_dir({"HOME": "/h"}) == Path("/h/.local/state/apf-mav/flightlogs")
    with pytest.raises(ConfigError, match=r"log.max_file_mb.*at most max_total_mb"):
        config_from_dict({"vehicle": {"name": "u"}, "log": {"max_file_mb": 10,
                                                             "max_total_mb": 5}}, env={})
    with pytest.raises(ConfigError, match=r"log.max_files"):
        config_from_dict({"vehicle": {"name": "u"}, "log": {"max_files": 0}}, env={})
    cfg = config_from_dict({"vehicle": {"name": "u"},
                            "log": {"dir": "${APF_TEST_LOGS:-}"}}, env={})
    assert cfg.log.dir is None  # an empty environment value takes the default
