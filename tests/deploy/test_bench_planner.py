"""insetnav bench planner: one quick measurement with tiny counts, shown both ways (the
CLI's JSON and its text); checks the JSON shape and that the whole per-scan figure is
measured on the crowded sequence, not exact timings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agent.params import NavigatorParams
from deploy.bench import planner
from deploy.bench.planner import baseline_static, make_scene
from deploy.bench.scan_sequence import CROWDED, PEOPLE
from deploy.cli import main


@pytest.fixture(scope="module")
def measured() -> dict:
    """One measurement (the two sequences take most of a minute to build on a loaded
    machine), the way the CLI asks for it with ``--plans 3 --beams 64``."""
    return planner.measure(3, (64,))


@pytest.fixture
def cli_output(measured, monkeypatch, capsys):
    """The CLI's output for ``args`` with :func:`planner.measure` answering from the
    module's one measurement (after checking it is asked for the same thing)."""
    def fake(plans: int, beams: tuple[int, ...]) -> dict:
        assert (plans, beams) == (3, (64,))
        return measured

    monkeypatch.setattr(planner, "measure", fake)

    def run(*args: str) -> str:
        assert main(["bench", "planner", "--plans", "3", "--beams", "64", *args]) == 0
        return capsys.readouterr().out
    return run


def test_json_shape(cli_output, measured) -> None:
    out = json.loads(cli_output("--json"))
    assert out == json.loads(json.dumps(measured))
    assert {"machine", "baseline_ms", "cases"} <= set(out)
    assert {"cpu", "cores", "numpy", "platform"} <= set(out["machine"])
    assert out["baseline_ms"] > 0
    keys = {"beams", "moving_fraction", "mode", "median_ms", "p90_ms", "p99_ms", "ratio"}
    combos = {(c["beams"], c["moving_fraction"], c["mode"]) for c in out["cases"]}
    assert combos == {(64, 0.0, "exact"), (64, 0.2, "exact"), (360, 0.2, "speed_only"),
                      (360, 0.2, "direction_only"), (360, 0.2, "worst_case")}
    for c in out["cases"]:
        assert set(c) == keys
        assert 0 < c["median_ms"] <= c["p90_ms"] <= c["p99_ms"]
        assert c["ratio"] == c["median_ms"] / out["baseline_ms"]
    # whole per-scan work (perception + planning) on the crowded sequence, one pass of it
    median, p99 = out["per_scan_ms_median"], out["per_scan_ms_p99"]
    assert math.isfinite(p99) and 0 < median <= p99
    info = out["per_scan"]
    assert info["scenario"] == CROWDED.scenario and info["robots"] == list(CROWDED.robots)
    assert info["scans"] == info["samples"] == 60 and info["passes"] == 1
    assert info["moving_beams_median"] > 10  # crowded: perception had moving beams to track
    # 360 crowded beams through perception and planning cost more than planning 64 static
    # beams with nothing to perceive (several times more; only the order is checked)
    static64 = next(c for c in out["cases"] if c["beams"] == 64 and c["moving_fraction"] == 0)
    assert median > static64["median_ms"]
    # every policy timed on the same 60 scans; the run's own one is the headline figure
    by_policy = out["per_scan_by_policy"]
    assert list(by_policy) == ["invariant_set", "decoupled", "orca", "dwa"]
    for row in by_policy.values():
        assert row["samples"] == 60 and 0 < row["median_ms"] <= row["p99_ms"]
    # the same work among people, one pass of its 200 scans
    people = out["per_scan_people"]
    assert people["scenario"] == PEOPLE.scenario and people["robots"] == list(PEOPLE.robots)
    assert people["scans"] == people["samples"] == 200 and people["passes"] == 1
    assert 0 < out["per_scan_people_ms_median"] <= out["per_scan_people_ms_p99"]
    assert people["moving_beams_median"] > 10  # walkers perceived as moving


def test_scene_has_the_requested_moving_fraction_and_baseline_is_the_static_rule() -> None:
    scene = make_scene(360, 0.2, np.random.default_rng(0))
    moving = np.any(scene.scan.velocities != 0, axis=1)
    assert moving.sum() == 72
    p = NavigatorParams()
    rho = np.array([2.0, 3.0])
    theta = np.array([0.0, np.pi / 2])
    d = baseline_static(rho, theta, np.array([0.0]), p.r_inflated)
    assert d[0] == pytest.approx(
        min((2.0 - p.r_inflated) / 2, (9 - p.r_inflated**2) / (2 * p.r_inflated)))


def test_bad_bench_option_exits_2(capsys) -> None:
    assert main(["bench", "planner", "--plans", "0"]) == 2


def test_human_output_labels_both_figures(cli_output) -> None:
    out = cli_output()
    only = next(line for line in out.splitlines() if line.startswith("planner-only"))
    assert "no perception" in only and "perfect per-beam velocities" in only
    whole = next(line for line in out.splitlines()
                 if line.startswith("whole per-scan: perception + planning"))
    assert "AgentRuntime.on_scan" in whole and "swap16" in whole and "60 scans" in whole
    people = next(line for line in out.splitlines()
                  if line.startswith("whole per-scan among people"))
    assert "hall_straight seed 0" in people and "200 scans" in people
    assert "load [" in out.splitlines()[0]
