"""insetnav plan: JSON output matches the planner; bad files exit 2 with a message."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.params import NavigatorParams
from agent.planner import Planner
from agent.scan import ScanInput
from deploy.cli import main

N = 36
INC = 2 * np.pi / N


def _write(tmp_path, data) -> str:
    f = tmp_path / "scan.json"
    f.write_text(json.dumps(data))
    return str(f)


def _scan_dict() -> dict:
    ranges: list = [2.0] * N
    ranges[3], ranges[5], ranges[7] = None, "inf", "-inf"
    vel = [[0.0, 0.0]] * N
    vel[18] = [0.3, -0.2]
    return {"angle_min": -np.pi, "angle_increment": INC, "range_min": 0.16, "range_max": 8.0,
            "ranges": ranges, "velocities": vel, "stamp": 3.5, "frame_id": "base_scan",
            "scan_time": 0.2, "time_increment": 0.0, "angle_max": np.pi - INC}


def test_json_output_matches_planner(tmp_path, capsys) -> None:
    path = _write(tmp_path, _scan_dict())
    assert main(["plan", "--scan", path, "--goal", "1.5", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ranges = np.full(N, 2.0)
    ranges[3], ranges[5], ranges[7] = np.nan, np.inf, -np.inf
    vel = np.zeros((N, 2))
    vel[18] = [0.3, -0.2]
    ref = Planner(NavigatorParams()).plan(
        ScanInput(ranges, -np.pi, INC, velocities=vel), np.array([1.5, 0.4]), 0.0)
    assert out["directions"] == pytest.approx(ref.directions.tolist())
    assert out["D"] == pytest.approx(ref.D.tolist())
    assert out["waypoint"] == pytest.approx(ref.waypoint.tolist())
    assert out["radius"] == pytest.approx(ref.radius)
    assert (out["mode"], out["status"]) == (ref.mode, ref.status)
    assert len(out["directions"]) == N + 1
    # the "-inf" beam is an obstacle at range_min, inside r_body + r_margin
    assert out["status"] == "margin_relaxed"
    for key in ("r_body", "r_margin", "horizon_s", "range_min", "range_max",
                "v_max_obstacle", "velocity_mode"):
        assert key in out["params"]
    assert out["params"]["horizon_s"] == pytest.approx(0.25)
    # the final approach's gain, derived: a_max / (2 v_max) with the defaults 2.5 and 0.22
    assert out["params"]["approach_gain"] is None
    assert out["params"]["approach_gain_used"] == pytest.approx(2.5 / 0.44)


def test_scan_limits_and_params_file_apply(tmp_path, capsys) -> None:
    d = _scan_dict()
    d["range_max"] = 1.0
    toml = tmp_path / "p.toml"
    toml.write_text('r_margin = 0.05\nvelocity_mode = "worst_case"\n')
    assert main(["plan", "--scan", _write(tmp_path, d), "--goal", "3", "0",
                 "--params", str(toml), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["params"]["range_max"] == 1.0
    assert out["params"]["r_margin"] == 0.05
    assert out["params"]["velocity_mode"] == "worst_case"
    assert max(out["D"]) <= 1.0


def test_text_output_names_waypoint_and_status(tmp_path, capsys) -> None:
    d = _scan_dict()
    d["ranges"][7] = 2.0
    assert main(["plan", "--scan", _write(tmp_path, d), "--goal", "0.5", "0"]) == 0
    text = capsys.readouterr().out
    assert "waypoint (scan frame): [0.5000, 0.0000]" in text
    assert "status: latched" in text


@pytest.mark.parametrize(
    ("mutate", "message"),
    [(lambda d: d.update(bogus=1), "unknown key 'bogus'"),
     (lambda d: d.pop("ranges"), "missing key 'ranges'"),
     (lambda d: d.update(ranges=[1.0, "far"]), "ranges[1]"),
     (lambda d: d.update(velocities=[[0, 0]]), "velocities"),
     (lambda d: d.update(ranges=[None] * N), "invalid"),
     (lambda d: d.update(angle_increment="x"), "angle_increment")],
)
def test_bad_scan_file_exits_2(tmp_path, capsys, mutate, message) -> None:
    d = _scan_dict()
    mutate(d)
    assert main(["plan", "--scan", _write(tmp_path, d), "--goal", "1", "0"]) == 2
    assert message in capsys.readouterr().err


def test_unreadable_files_exit_2(tmp_path, capsys) -> None:
    assert main(["plan", "--scan", str(tmp_path / "none.json"), "--goal", "1", "0"]) == 2
    assert "cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["plan", "--scan", str(bad), "--goal", "1", "0"]) == 2
    assert "not valid JSON" in capsys.readouterr().err
