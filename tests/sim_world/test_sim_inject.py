"""The fault layer (sim_world.inject) and the lockstep answer ledger (sim_world.ledger)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.errors import ScenarioError
from schemas.faults import FaultConfig, faults_from_mapping, load_faults
from sim_world.inject import FaultInjector, FrameDelivery, ScanDelivery
from sim_world.ledger import AnswerLedger

RANGES = np.linspace(0.5, 3.0, 36).astype(np.float32)
NAMES = ("r1", "r2", "h1")
POSES = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 1.0], [0.0, 2.0, -1.0]])


def _injector(table: dict, seed: int = 0) -> FaultInjector:
    return FaultInjector(faults_from_mapping(table), 0.16, 8.0, np.random.default_rng(seed))


def _run_scans(inj: FaultInjector, n: int, period: float = 0.2, until: float | None = None):
    """Capture n scans of r1 at ``period``; collect deliveries with their release time."""
    out: list[tuple[float, ScanDelivery]] = []
    dt = 0.01
    end = until if until is not None else n * period + 5.0
    steps = round(end / dt)
    next_scan = 0
    for k in range(steps + 1):
        t = k * dt
        if next_scan < n and t >= next_scan * period - 1e-9:
            inj.scan("r1", next_scan * period, RANGES)
            next_scan += 1
        out.extend((t, d) for d in inj.due(t))
    return out


def test_no_faults_is_inactive_and_passes_everything_at_once():
    assert not FaultConfig().active()
    inj = _injector({})
    got = _run_scans(inj, 50)
    assert [round(d.stamp, 6) for _, d in got] == [round(0.2 * i, 6) for i in range(50)]
    assert all(math.isclose(t, d.stamp, abs_tol=1e-9) for t, d in got)
    assert not inj.counts


@pytest.mark.parametrize("loss", [0.1, 0.3, 0.5])
def test_scan_loss_rate_matches_within_binomial_bounds(loss):
    inj = _injector({"scan": {"loss": loss}})
    n = 4000
    delivered = len(_run_scans(inj, n))
    sd = math.sqrt(n * loss * (1 - loss))
    assert abs((n - delivered) - n * loss) < 4 * sd
    assert inj.counts["scan/lost"] == n - delivered


def test_bursts_lose_every_scan_for_their_length():
    inj = _injector({"scan": {"burst_hz": 0.2, "burst_s": 1.0}})
    got = {round(d.stamp, 6) for _, d in _run_scans(inj, 2000)}
    stamps = [round(0.2 * i, 6) for i in range(2000)]
    lost = [s for s in stamps if s not in got]
    assert inj.counts["scan/lost_in_burst"] == len(lost) > 0
    # losses come in runs: a burst of 1 s at 5 Hz takes about 5 scans in a row
    runs, current = [], 1
    for a, b in itertools.pairwise(lost):
        if math.isclose(b - a, 0.2, abs_tol=1e-6):
            current += 1
        else:
            runs.append(current)
            current = 1
    runs.append(current)
    assert np.median(runs) >= 4
    # about rate * duration bursts (Poisson), each ~1 s: ~ 0.2 * 400 s = 80 bursts
    assert 40 < len(runs) < 130


@given(delay=st.floats(0.0, 0.5), jitter=st.floats(0.0, 0.3), seed=st.integers(0, 2**16))
@settings(max_examples=40, deadline=None)
def test_delay_and_jitter_bound_every_release(delay, jitter, seed):
    inj = _injector({"scan": {"delay_s": delay, "jitter_s": jitter}}, seed)
    got = _run_scans(inj, 40)
    assert len(got) == 40
    for released_at, d in got:
        lateness = released_at - d.stamp
        assert delay - 1e-6 <= lateness <= delay + jitter + 0.01 + 1e-6  # + one 10 ms step


def test_duplicates_and_reorders_are_counted_and_visible_on_the_wire():
    inj = _injector({"scan": {"duplicate": 0.2, "reorder": 0.2}}, seed=4)
    got = [d.stamp for _, d in _run_scans(inj, 1000)]
    dups = len(got) - len(set(got))
    assert dups == inj.counts["scan/duplicated"] > 100
    inversions = sum(1 for a, b in itertools.pairwise(got) if b < a)
    assert inversions == inj.counts["scan/reordered"] > 100
    assert len(set(got)) == 1000  # nothing lost


def test_noise_and_spurious_returns_change_only_what_they_should():
    ranges = np.full(2000, 2.0, dtype=np.float32)
    ranges[:100] = np.inf  # no return
    inj = _injector({"scan": {"noise_std": 0.05}})
    inj.scan("r1", 0.0, ranges)
    (noisy,) = inj.due(0.0)
    assert np.all(np.isinf(noisy.ranges[:100]))
    assert abs(float(np.std(noisy.ranges[100:])) - 0.05) < 0.005
    assert np.all(ranges[100:] == 2.0)  # the capture is not modified in place
    inj = _injector({"scan": {"spurious": 0.1}})
    inj.scan("r1", 0.0, ranges)
    (ghosted,) = inj.due(0.0)
    changed = ghosted.ranges != ranges
    assert inj.counts["scan/spurious_beams"] == int(np.count_nonzero(changed)) > 100
    assert np.all((ghosted.ranges[changed] >= 0.16) & (ghosted.ranges[changed] <= 8.0))


def test_only_the_listed_robots_get_scan_faults():
    inj = _injector({"scan": {"loss": 1.0, "robots": ["r2"]}})
    inj.scan("r1", 0.0, RANGES)
    inj.scan("r2", 0.0, RANGES)
    assert [d.robot_id for d in inj.due(0.0)] == ["r1"]


def _frames(inj: FaultInjector, n: int, period: float = 0.05) -> list[FrameDelivery]:
    out = []
    for k in range(n):
        inj.frame(k * period, k + 1, NAMES, POSES)
        out.extend(inj.due(k * period))
    out.extend(inj.due(1e9))
    return out


def test_dropouts_occlude_a_body_for_their_length():
    inj = _injector({"pose": {"dropout_hz": 0.5, "dropout_s": 0.5}}, seed=1)
    got = _frames(inj, 4000)
    hidden = np.array([f.occluded for f in got])
    assert inj.counts["pose/occluded"] == int(hidden.sum()) > 0
    runs = []
    for col in hidden.T:
        edges = np.flatnonzero(np.diff(np.concatenate([[0], col.astype(int), [0]])))
        runs += list((edges[1::2] - edges[::2]) * 0.05)
    assert np.median(runs) == pytest.approx(0.5, abs=0.06)


def test_swap_and_teleport_move_poses_not_names():
    inj = _injector({"pose": {"swap": 1.0}}, seed=2)
    (f,) = _frames(inj, 1)
    assert f.names == NAMES
    moved = [i for i in range(3) if not np.allclose(f.poses[i], POSES[i])]
    assert len(moved) == 2 and sorted(map(tuple, f.poses[moved])) == sorted(
        map(tuple, POSES[moved][::-1]))
    inj = _injector({"pose": {"teleport": 1.0, "teleport_m": 1.5, "bodies": ["r2"]}})
    (f,) = _frames(inj, 1)
    assert np.allclose(f.poses[[0, 2]], POSES[[0, 2]])
    assert math.hypot(*(f.poses[1, :2] - POSES[1, :2])) == pytest.approx(1.5)


def test_clock_skew_shifts_stamps_and_drops_frames_before_the_clock():
    inj = _injector({"pose": {"clock_skew_s": -0.07}})
    got = _frames(inj, 10)
    assert [round(f.stamp, 6) for f in got] == [round(0.05 * k - 0.07, 6) for k in range(2, 10)]
    assert inj.counts["pose/before_clock"] == 2


def test_the_same_seed_gives_the_same_faults():
    table = {"scan": {"loss": 0.2, "jitter_s": 0.1, "reorder": 0.1, "spurious": 0.01},
             "pose": {"swap": 0.1, "teleport": 0.1, "dropout_hz": 1, "dropout_s": 0.2}}
    runs = []
    for _ in range(2):
        inj = _injector(table, seed=9)
        scans = [(t, d.stamp, d.ranges.tobytes()) for t, d in _run_scans(inj, 200)]
        frames = [(f.stamp, f.poses.tobytes(), f.occluded.tobytes()) for f in _frames(inj, 200)]
        runs.append((scans, frames))
    assert runs[0] == runs[1]


def test_fault_files_reject_unknown_keys_and_bad_values(tmp_path):
    bad = tmp_path / "f.toml"
    bad.write_text("[scan]\nlos = 0.1\n")
    with pytest.raises(ScenarioError, match=r"\[faults\]\.scan\.los: unknown key"):
        load_faults(bad)
    bad.write_text("[faults.pose]\ndelay_s = -1\n")
    with pytest.raises(ScenarioError, match=r"pose\.delay_s"):
        load_faults(bad)
    good = tmp_path / "g.toml"
    good.write_text("[faults.scan]\nloss = 0.3\n")
    assert load_faults(good).scan.loss == 0.3


# -- the ledger ---------------------------------------------------------------------------

def _frame(stamp: float, number: int, hidden: tuple[bool, ...] = (False, False, False)):
    return FrameDelivery(stamp, number, NAMES, POSES, np.array(hidden))


def test_ledger_follows_the_bridge_frame_rule_and_occlusion():
    led = AnswerLedger()
    assert led.frame(_frame(0.1, 1), ["r1", "r2"]) == {"r1", "r2"}
    assert led.frame(_frame(0.1, 1), ["r1", "r2"]) == set()  # duplicate
    assert led.frame(_frame(0.05, 3), ["r1", "r2"]) == set()  # stamp goes back
    assert led.frame(_frame(0.2, 2), ["r1", "r2"]) == {"r1", "r2"}  # a dropped one set nothing
    assert led.frame(_frame(0.25, 2), ["r1", "r2"]) == set()  # number does not advance
    assert led.frame(_frame(0.3, 4, (False, True, False)), ["r1", "r2"]) == {"r1"}


def test_ledger_holds_a_scan_until_its_pose_went_out_and_settles_on_any_answer_in_range():
    led = AnswerLedger()
    led.frame(_frame(0.1, 1), ["r1"])
    led.hold(ScanDelivery("r1", 0.15, RANGES))
    assert led.ready() == []
    led.frame(_frame(0.2, 2), ["r1"])
    (scan,) = led.ready()
    led.scan("r1", scan.stamp)
    assert led.plans_due(["r1"]) == {"r1": 0.15}
    led.plan_answered("r1", 0.15)
    assert led.plans_due(["r1"]) == {}
    led.scan("r1", 0.1)  # older than what the agent answered: dropped by it, owes nothing
    assert led.plans_due(["r1"]) == {}
    # two scans out before either is answered: either answer settles both
    led.frame(_frame(0.6, 3), ["r1"])
    led.scan("r1", 0.5)
    led.scan("r1", 0.4)
    assert led.plans_due(["r1"]) == {"r1": 0.5}
    led.plan_answered("r1", 0.4)
    assert led.plans_due(["r1"]) == {}
    assert led.plans_due([]) == {}
