"""insetnav bench sim: tiny sizes; checks the JSON shape and the option parsing, not timings."""

from __future__ import annotations

import json

from deploy.cli import main


def test_json_shape(capsys) -> None:
    argv = ["bench", "sim", "--json", "--robots", "2,3", "--beams", "16", "--rounds", "2",
            "--reference-every", "1"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"cpu", "cores", "numpy", "platform", "loadavg"} <= set(out["machine"])
    assert [(c["robots"], c["beams"]) for c in out["cases"]] == [(2, 16), (3, 16)]
    for c in out["cases"]:
        assert c["rounds"] == 2 and c["steps"] == 40
        for key in ("scan_round_ms", "cast_ms", "physics_step_ms"):
            assert 0 < c[f"{key}_min"] <= c[f"{key}_p10"] <= c[f"{key}_median"] <= c[f"{key}_p90"]
        assert c["dense_cast_ms_median"] > 0 and c["speedup_vs_dense"] > 0
        assert c["scan_round_cpu_ms_median"] >= 0 and c["physics_step_cpu_ms_median"] >= 0


def test_bad_options_exit_2(capsys) -> None:
    assert main(["bench", "sim", "--robots", "0"]) == 2
    assert main(["bench", "sim", "--robots", "8,x"]) == 2
    assert main(["bench", "sim", "--rounds", "0"]) == 2
