"""Link fault injection of the mock autopilot (sitl/faults.py): seeded, rates as set."""

from __future__ import annotations

import pytest

from sitl.autopilot_config import AutopilotConfig, FaultsConfig, LinkFaults
from sitl.faults import DelayLine, FaultInjector

pytestmark = pytest.mark.unit


def _decisions(faults: LinkFaults, seed: int, n: int = 5000) -> list[list[float]]:
    inj = FaultInjector(faults, seed)
    return [inj.deliveries(float(i)) for i in range(n)]


def test_same_seed_same_faults_other_seed_other_faults() -> None:
    f = LinkFaults(loss_probability=0.2, duplicate_probability=0.1, delay_ms=10, jitter_ms=5)
    assert _decisions(f, 1) == _decisions(f, 1)
    assert _decisions(f, 1) != _decisions(f, 2)


def test_loss_duplication_and_delay_rates() -> None:
    f = LinkFaults(loss_probability=0.2, duplicate_probability=0.5, delay_ms=30, jitter_ms=10)
    out = _decisions(f, 7, 20_000)
    lost = sum(1 for d in out if not d) / len(out)
    dup = sum(1 for d in out if len(d) == 2) / len(out)
    assert lost == pytest.approx(0.2, abs=0.015)
    assert dup == pytest.approx(0.8 * 0.5, abs=0.015)  # of the packets not lost
    delays = [t - i for i, d in enumerate(out) for t in d]
    assert min(delays) >= 0.030 and max(delays) <= 0.040


def test_no_faults_delivers_once_immediately() -> None:
    inj = FaultInjector(LinkFaults(), 0)
    assert not inj.active
    assert inj.deliveries(3.5) == [3.5]


def test_delay_line_releases_in_time_order() -> None:
    line: DelayLine[str] = DelayLine()
    line.push(2.0, "b")
    line.push(1.0, "a")
    line.push(2.0, "c")
    assert line.pop_due(0.5) == []
    assert line.next_due_s() == 1.0
    assert line.pop_due(2.0) == ["a", "b", "c"]
    assert len(line) == 0


def test_direction_selection_and_config_errors() -> None:
    fc = FaultsConfig(both=LinkFaults(loss_probability=0.1),
                      outbound=LinkFaults(delay_ms=5))
    assert fc.for_inbound().loss_probability == 0.1
    assert fc.for_outbound().delay_ms == 5 and fc.for_outbound().loss_probability == 0
    with pytest.raises(ValueError, match="loss_probability"):
        LinkFaults(loss_probability=1.5)
    with pytest.raises(ValueError, match="links"):
        AutopilotConfig(links=["udp://127.0.0.1:14540"])
    with pytest.raises(ValueError, match=r"udpout://127\.0\.0\.1:14540"):
        AutopilotConfig(links=["127.0.0.1:14540"])
    with pytest.raises(ValueError, match="Extra inputs"):
        AutopilotConfig.model_validate({"dialekt": "px4"})
