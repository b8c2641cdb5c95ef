"""insetnav bench sim: tiny sizes; checks the JSON shape, the option parsing, the peak layout
and the plans the monitor holds, not timings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deploy.bench.sim import PEAK_RADIUS_M, bench_plans, peak_layout, peak_scenario
from deploy.cli import main
from sim_world.build import world_from_scenario

R_BODY = 0.105  # m, the circle swap's robots


def test_json_shape(capsys) -> None:
    argv = ["bench", "sim", "--json", "--robots", "2,3", "--beams", "16", "--rounds", "2",
            "--reference-every", "1"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"cpu", "cores", "numpy", "platform", "loadavg"} <= set(out["machine"])
    assert [(c["robots"], c["beams"]) for c in out["cases"]] == [(2, 16), (3, 16)]
    for c in out["cases"]:
        assert c["rounds"] == 2 and c["steps"] == 40
        for key in ("scan_round_ms", "cast_ms", "physics_step_ms", "physics_step_no_plans_ms",
                    "peak_scan_round_ms", "peak_cast_ms", "peak_physics_step_ms"):
            assert 0 < c[f"{key}_min"] <= c[f"{key}_p10"] <= c[f"{key}_median"] <= c[f"{key}_p90"]
        for p in ("", "peak_"):
            assert c[f"{p}dense_cast_ms_median"] > 0 and c[f"{p}speedup_vs_dense"] > 0
            assert c[f"{p}scan_round_cpu_ms_median"] >= 0
            assert c[f"{p}physics_step_cpu_ms_median"] >= 0
            # one open plan per robot in every timed step (two while a body window overlaps)
            assert c["robots"] <= c[f"{p}open_plans_min"] <= c[f"{p}open_plans_max"]
            assert c[f"{p}open_plans_max"] <= 2 * c["robots"]
            assert c[f"{p}collisions"] == 0
        # the peak crowd turns rigidly with plans free of the others: nothing to report
        assert c["peak_contract_violations"] == 0
        assert c["peak_max_centre_distance_m"] <= PEAK_RADIUS_M
        assert c["peak_min_gap_m"] > 0


def test_bad_options_exit_2(capsys) -> None:
    assert main(["bench", "sim", "--robots", "0"]) == 2
    assert main(["bench", "sim", "--robots", "8,x"]) == 2
    assert main(["bench", "sim", "--rounds", "0"]) == 2
    assert main(["bench", "sim", "--robots", "300", "--rounds", "1"]) == 2  # no such swap


@pytest.mark.parametrize("n", [1, 2, 8, 64, 256])
def test_peak_layout_is_within_2_m_collision_free_and_seeded(n: int) -> None:
    poses = peak_layout(n, R_BODY, np.random.default_rng(3))
    assert poses.shape == (n, 3) and np.all(np.isfinite(poses))
    assert np.hypot(poses[:, 0], poses[:, 1]).max() <= PEAK_RADIUS_M
    if n > 1:
        d = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1])
        np.fill_diagonal(d, np.inf)
        assert d.min() > 2 * R_BODY
    assert np.array_equal(poses, peak_layout(n, R_BODY, np.random.default_rng(3)))
    assert not np.array_equal(poses, peak_layout(n, R_BODY, np.random.default_rng(4)))


def test_peak_layout_packs_the_crowd_and_refuses_what_does_not_fit() -> None:
    poses = peak_layout(64, R_BODY, np.random.default_rng(0))
    # 64 robots at the 0.15 m gap fill a disc of about 1.6 m, not the whole 2 m
    assert np.hypot(poses[:, 0], poses[:, 1]).max() < 1.8
    with pytest.raises(ValueError, match="do not fit"):
        peak_layout(400, R_BODY, np.random.default_rng(0))


def test_plans_are_free_discs_and_the_monitor_holds_one_per_robot() -> None:
    world = world_from_scenario(peak_scenario(16, 36, np.random.default_rng(0)),
                                np.random.default_rng(0))
    plans = bench_plans(world, seq=1)
    assert [rid for rid, _ in plans] == world.ids
    snap = world.snapshot()
    for i, (_, plan) in enumerate(plans):
        assert 0 < plan.radius <= 0.5 and plan.status == "ok"
        w = np.array([plan.waypoint_x, plan.waypoint_y])
        # the robot is on its disc's boundary, the disc (inflated by its body) is free
        assert np.hypot(*(snap.poses[i, :2] - w)) == pytest.approx(plan.radius)
        others = np.delete(np.arange(len(snap.ids)), i)
        gaps = np.hypot(*(snap.poses[others, :2] - w).T) - snap.radii[others]
        assert gaps.min() >= plan.radius + snap.radii[i]
        world.on_plan(snap.ids[i], plan)
    assert world.contract is not None and world.contract.n_open_plans == 0  # not adopted yet
    world.step()
    assert world.contract.n_open_plans == 16
