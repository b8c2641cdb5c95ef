"""insetnav bench soak: a 30 s patrol soak of two robots over real processes (JSON shape, every
process sampled, robots still driving after their first arrival), and the window and growth
arithmetic against hand numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from deploy.bench.common import ProcSample
from deploy.bench.soak import growth_pct, soak_scenario, window_stats
from deploy.cli import main
from schemas.errors import ScenarioError
from schemas.scenario import load_scenario

# two robots on parallel 0.6 m tracks, 1 m apart: a leg takes ~12 s of sim time
TINY = """
name = "patrol2"
duration_s = 20
[world]
bounds = [-1.5, -1.5, 1.5, 1.5]
[[robots]]
id = "r1"
start = [-0.3, -0.5, 0.0]
goal = [0.3, -0.5]
[[robots]]
id = "r2"
start = [0.3, 0.5, 3.14159]
goal = [-0.3, 0.5]
"""
EXPECTED = {"launcher", "sim_world", "mocap_bridge", "agent_r1", "agent_r2"}


@pytest.mark.integration
def test_short_soak_samples_every_process_and_keeps_robots_moving(capsys, tmp_path) -> None:
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(TINY)
    out = tmp_path / "soak"
    argv = ["bench", "soak", "--minutes", "0.5", "--scenario", str(scenario), "--sample-s", "1",
            "--warmup-s", "5", "--window-s", "5", "--out", str(out), "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert json.loads((out / "soak.json").read_text()) == report
    assert "| agent_r1 |" in (out / "soak.md").read_text()
    required = {"machine", "loadavg_after", "soak_wall_s", "sim_time_s", "real_time_factor",
                "real_time_factor_start", "real_time_factor_end", "legs", "laps",
                "collisions", "processes", "pass", "ended_early", "start_window_s",
                "end_window_s"}
    assert required <= set(report)
    assert not report["ended_early"] and 29.0 <= report["soak_wall_s"] <= 32.0
    assert report["machine"]["cores"] >= 1 and report["real_time_factor"] > 0
    # the sim kept stepping (the run was not over at the first arrivals, ~12 s sim time)
    assert report["sim_time_s"] > 24.0
    assert set(report["processes"]) == EXPECTED
    for name, p in report["processes"].items():
        assert p["alive_at_end"], name
        assert p["samples"] >= 25, (name, p["samples"])  # one a second for 30 s
        times = [row[0] for row in p["timeline"]]
        assert times == sorted(times) and len(times) == p["samples"]
        assert p["rss_mb_start"] > 10 and p["rss_mb_end"] > 10
        assert p["rss_growth_pct"] == pytest.approx(
            growth_pct(p["rss_mb_start"], p["rss_mb_end"]))
        assert p["cpu_pct_start"] >= 0 and p["cpu_s_soak"] > 0
        assert p["pass"] == (p["rss_growth_pct"] < 5.0)
    # patrol: back at the start after reaching the goal, i.e. moving after the first arrival
    assert max(report["laps"].values()) >= 1
    assert all(n >= 1 for n in report["legs"].values())
    assert report["collisions"] >= 0
    assert (out / "run" / "metrics.json").exists()


def _samples(rows: list[tuple[float, float, float]]) -> list[ProcSample]:
    return [ProcSample(t=t, cpu_s=cpu, rss_mb=rss, pss_mb=rss, threads=1) for t, cpu, rss in rows]


def test_growth_against_hand_numbers() -> None:
    assert growth_pct(100.0, 104.0) == pytest.approx(4.0)
    assert growth_pct(200.0, 190.0) == pytest.approx(-5.0)
    assert growth_pct(80.0, 84.0) == pytest.approx(5.0)
    for start, end in ((0.0, 10.0), (math.nan, 10.0), (10.0, math.nan), (-1.0, 1.0)):
        assert math.isnan(growth_pct(start, end))


def test_window_stats_against_hand_numbers() -> None:
    # t (s), CPU s used so far, RSS MB: half a core until t = 4, then a full core
    samples = _samples([(0.0, 0.0, 100.0), (2.0, 1.0, 101.0), (4.0, 2.0, 103.0),
                        (6.0, 4.0, 104.0), (8.0, 6.0, 110.0)])
    first = window_stats(samples, 0.0, 4.0)  # inclusive bounds: three samples
    assert first is not None and first.samples == 3
    assert first.rss_mb == pytest.approx(101.0) and first.cpu_pct == pytest.approx(50.0)
    last = window_stats(samples, 4.0, 8.0)
    assert last is not None and last.rss_mb == pytest.approx(104.0)
    assert last.cpu_pct == pytest.approx(100.0)
    assert growth_pct(first.rss_mb, last.rss_mb) == pytest.approx(100.0 * 3.0 / 101.0)
    assert window_stats(samples, 8.0, 9.0) is None  # one sample: no rate


def test_soak_scenario_forces_lockstep_patrol(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    s = soak_scenario(load_scenario(path))
    assert s.lockstep and s.sim.patrol and s.duration_s >= 1e5
    assert [r.id for r in s.robots] == ["r1", "r2"]
    path.write_text(TINY.replace("goal = [0.3, -0.5]", "goal = [-0.28, -0.5]"))
    with pytest.raises(ScenarioError, match=r"robots\[0\].goal: \[sim\].patrol"):
        soak_scenario(load_scenario(path))


@pytest.mark.parametrize("bad", [["--minutes", "0.1", "--warmup-s", "60"],
                                 ["--minutes", "0"], ["--sample-s", "40"],
                                 ["--scenario", "no_such_scenario"]])
def test_bad_options_exit_2_before_anything_starts(capsys, bad: list[str]) -> None:
    assert main(["bench", "soak", *bad]) == 2
    assert "insetnav bench soak:" in capsys.readouterr().err
