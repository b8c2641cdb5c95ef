"""insetnav bench planner: a quick run with tiny counts; checks the JSON shape, not timings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.params import NavigatorParams
from deploy.bench_planner import baseline_static, make_scene
from deploy.cli import main


def test_json_shape(capsys) -> None:
    assert main(["bench", "planner", "--json", "--plans", "3", "--beams", "64"]) == 0
    out = json.loads(capsys.readouterr().out)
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
