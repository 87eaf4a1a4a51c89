"""The world's record: the monitor, its trajectory CSV files, the status and the summary.

Split from :mod:`sitl.world`. :class:`WorldRecord` steps the :class:`~sitl.monitor.Monitor`
on each vehicle's truth, appends the trajectory rows to ``trajectory.csv`` (one vehicle)
or ``trajectory_<vehicle>.csv`` as they are made (a SITL that runs for hours keeps no
trajectory in RAM), builds the status messages and writes
``summary.json`` into ``out_dir``.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from apf_mav.scenario import Scenario
from sitl.config import MonitorConfig
from sitl.monitor import Monitor, TruthSample, VehiclePlan, VehicleStep

log = logging.getLogger("sitl.world")


class WorldRecord:
    """The monitor of ``plans`` flying ``scenario``, and the files it writes to ``out_dir``
    (None: nothing is written, no trajectory is kept)."""

    def __init__(self, scenario: Scenario, plans: Sequence[VehiclePlan],
                 settings: MonitorConfig, out_dir: str | Path | None) -> None:
        self.scenario = scenario
        self.plans = list(plans)
        self.settings = settings
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.monitor = Monitor(scenario, self.plans,
                               vehicle_clearance=settings.vehicle_clearance,
                               record_rows=settings.trajectory)
        self._files: dict[str, Any] = {}

    @property
    def planner_label(self) -> str:
        """The summary's planner: ``[monitor] planner``, else the scenario's model."""
        if self.settings.planner:
            return self.settings.planner
        name = self.scenario.spec.planner.get("model")
        return str(name) if name else "external"

    def step(self, t_s: float, truths: Mapping[str, TruthSample]) -> dict[str, VehicleStep]:
        """One monitor step at scenario time ``t_s``; its trajectory rows are written."""
        steps = self.monitor.step(t_s, truths)
        self.flush_trajectory()
        return steps

    def summary(self, duration_s: float) -> dict[str, Any]:
        """The run's summary over ``duration_s`` of scenario time."""
        return self.monitor.summary(self.planner_label, duration_s)

    def waiting(self, start_on: str, published: int) -> dict[str, Any]:
        """The status message before the scenario clock's start."""
        return {"state": "waiting", "scenario": self.scenario.name, "start_on": start_on,
                "published": published}

    def status(self, t_s: float, steps: Mapping[str, VehicleStep], duration_s: float,
               published: int, dropped: int) -> dict[str, Any]:
        """The status message of a running scenario at ``t_s`` (``steps``: the monitor's
        last step; ``published``/``dropped``: the sensor's messages so far)."""
        vehicles = {}
        for name, st in steps.items():
            vehicles[name] = {
                "position_error_m": round(st.position_error_m, 4),
                "velocity_error_m_s": round(st.velocity_error_m_s, 4),
                "min_clearance_m": _json_float(st.min_clearance_m),
                "captured_now": st.captured_now,
            }
        summary = self.summary(t_s)
        return {"state": "running", "scenario": self.scenario.name, "t_s": round(t_s, 3),
                "duration_s": duration_s, "collisions": summary["collisions"],
                "min_clearance_m": summary["min_clearance_m"],
                "captured": summary["captured"], "vehicles": vehicles,
                "published": published, "dropped": dropped}

    def flush_trajectory(self) -> None:
        """Append the monitor's new trajectory rows to the CSV files and drop them from
        memory (a SITL that runs for hours must not keep its trajectory in RAM)."""
        if not self.settings.trajectory:
            return
        if self.out_dir is None:
            for plan in self.plans:  # nowhere to write: keep nothing
                del self.monitor.trajectory_rows(plan.name)[:]
            return
        if not self._files:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            single = len(self.plans) == 1
            for plan in self.plans:
                name = "trajectory.csv" if single else f"trajectory_{plan.name}.csv"
                fh = (self.out_dir / name).open("w", newline="", encoding="utf-8")
                writer = csv.writer(fh)
                writer.writerow(self.monitor.trajectory_header())
                self._files[plan.name] = (fh, writer)
        for plan in self.plans:
            rows = self.monitor.trajectory_rows(plan.name)
            self._files[plan.name][1].writerows(rows)
            del rows[:]

    def write_outputs(self, summary: dict[str, Any]) -> None:
        """Write ``summary.json``, the last trajectory rows, and close the CSV files."""
        if self.out_dir is None:
            return
        out = self.out_dir
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                          encoding="utf-8")
        self.flush_trajectory()
        for fh, _ in self._files.values():
            fh.close()
        self._files.clear()
        log.info("world: wrote %s", out / "summary.json")


def _json_float(x: float) -> float | None:
    return round(float(x), 4) if math.isfinite(x) else None
