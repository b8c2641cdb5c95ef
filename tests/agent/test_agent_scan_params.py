"""Scan preprocessing rules and the parameters model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.constraints import direction_basis
from agent.errors import InvalidParamsError, InvalidScanError
from agent.params import NavigatorParams, load_params, params_from_mapping
from agent.scan import ScanInput, measurement_points
from agent.waypoint import closest_on_rays


def test_rep117_rules() -> None:
    p = NavigatorParams()
    ranges = np.array([np.inf, -np.inf, np.nan, 9.0, 0.05, 2.0])
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.5, 0.5], [0.0, 0.0], [0.2, 0.0]])
    ms = measurement_points(ScanInput(ranges, 0.0, 0.5, velocities=vel), p)
    rho = np.hypot(ms.points[:, 0], ms.points[:, 1])
    assert rho == pytest.approx([8.0, 0.16, 8.0, 0.16, 2.0])  # NaN dropped
    assert ms.moving.tolist() == [False, False, False, False, True]  # sensing limits static
    assert np.all(ms.velocities[:4] == 0)
    assert math.atan2(ms.points[4, 1], ms.points[4, 0]) == pytest.approx(2.5)


def test_too_many_invalid_beams() -> None:
    p = NavigatorParams(max_invalid_fraction=0.25)
    ranges = np.array([1.0, np.nan, np.nan, 1.0])
    with pytest.raises(InvalidScanError, match="invalid"):
        measurement_points(ScanInput(ranges, 0.0, 0.1), p)


def test_flags_shape_checked() -> None:
    with pytest.raises(InvalidScanError, match="moving"):
        measurement_points(ScanInput(np.ones(4), 0.0, 0.1, moving=np.ones(3, bool)),
                           NavigatorParams())


def test_defaults_are_turtlebot3_burger_and_gains_fit_limits() -> None:
    p = NavigatorParams()
    assert (p.r_body, p.v_max, p.w_max, p.range_min, p.range_max) == (
        0.105, 0.22, 2.84, 0.16, 8.0)
    k1, k2 = p.gains()
    assert k1 <= p.v_max
    assert p.k0 == 3.0
    assert k2 * math.sqrt(math.pi / 2) + k1 * p.k0 == pytest.approx(p.w_max)
    f = NavigatorParams(forward_only=True)
    k1f, k2f = f.gains()
    assert k2f * math.sqrt(math.pi) + k1f * f.k0 == pytest.approx(f.w_max)
    assert p.horizon == pytest.approx(0.25)
    # the margin is its budget: latency + braking lag + 2-sigma sensing + velocity error
    certified = 0.25 + 0.22 / 2.5 + 0.05  # period + braking + actuation latency
    budget = 0.22 * 0.05 + 0.22 ** 2 / (2 * 2.5) + 2 * math.hypot(0.01, 0.002) + 0.02 * certified
    assert p.certified_horizon == pytest.approx(certified)
    assert p.margin == pytest.approx(budget) and p.r_inflated == pytest.approx(0.105 + budget)
    assert p.clearance_radius == pytest.approx(max(0.105 + budget, 0.16))
    assert NavigatorParams(r_margin=0.03).r_inflated == pytest.approx(0.135)


def test_unknown_key_named() -> None:
    with pytest.raises(InvalidParamsError, match="unknown key 'v_maxx'"):
        params_from_mapping({"v_maxx": 1.0})


@pytest.mark.parametrize("bad", [{"k1": 1.0}, {"k2": 3.0}, {"range_min": 9.0}, {"v_max": -1},
                                 {"velocity_mode": "psychic"}])
def test_bad_values_rejected(bad) -> None:
    with pytest.raises(InvalidParamsError, match=next(iter(bad)) if "k" not in bad else "k"):
        params_from_mapping(bad)


def test_frozen() -> None:
    p = NavigatorParams()
    with pytest.raises(ValueError):
        p.v_max = 1.0  # type: ignore[misc]


def test_load_toml(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_text('velocity_mode = "worst_case"\nr_margin = 0.05\n')
    assert load_params(f).velocity_mode == "worst_case"
    g = tmp_path / "a.toml"
    g.write_text('[agent]\nforward_only = true\n')
    assert load_params(g).forward_only
    h = tmp_path / "b.toml"
    h.write_text('bogus = 1\n')
    with pytest.raises(InvalidParamsError, match="bogus"):
        load_params(h)
    with pytest.raises(InvalidParamsError, match="cannot read"):
        load_params(tmp_path / "missing.toml")


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 720), st.floats(-7.0, 7.0), st.floats(-0.1, 0.1),
       st.integers(0, 2**32 - 1))
def test_cached_beam_basis_is_the_direction_basis(n: int, angle_min: float, step: float,
                                                  seed: int) -> None:
    """The per-layout cache of beam angles and [cos, sin, 1] rows is what computing them
    for these directions gives, bit for bit, and the waypoint choice is the same with it."""
    scan = ScanInput(ranges=np.ones(n), angle_min=angle_min, angle_increment=step)
    want = angle_min + step * np.arange(n)
    assert np.all(np.abs(np.remainder(scan.angles() - want + math.pi, 2 * math.pi)
                         - math.pi) < 1e-12)
    assert np.all((scan.angles() > -math.pi) & (scan.angles() <= math.pi))
    bearing = float(np.random.default_rng(seed).uniform(-np.pi, np.pi))
    directions = np.append(scan.angles(), bearing)
    basis = np.concatenate([scan.basis(), direction_basis(directions[-1:])])
    assert np.array_equal(basis, direction_basis(directions))
    d = np.random.default_rng(seed).uniform(0.0, 3.0, n + 1)
    goal = np.array([np.cos(bearing), np.sin(bearing)]) * 2.0
    assert closest_on_rays(directions, d, goal, basis=basis) == closest_on_rays(directions, d,
                                                                                goal)
