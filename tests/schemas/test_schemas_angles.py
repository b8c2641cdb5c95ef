"""schemas.angles.wrap_angle against exact arithmetic."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from schemas.angles import wrap_angle

ANGLES = st.floats(-1e4, 1e4, allow_nan=False)


@given(ANGLES)
def test_a_wrapped_angle_is_in_range_and_a_whole_number_of_turns_away(a: float) -> None:
    w = wrap_angle(a)
    assert isinstance(w, float)
    assert -math.pi < w <= math.pi
    # exact rational arithmetic: (a - w) / 2 pi is an integer, up to the rounding of two
    # subtractions near |a| (a few ulps of max(|a|, pi))
    turns = (Fraction(a) - Fraction(w)) / Fraction(2.0 * math.pi)
    ulp = math.ulp(max(abs(a), math.pi))
    assert abs(turns - round(turns)) * Fraction(2.0 * math.pi) <= 4 * Fraction(ulp)


@given(st.lists(ANGLES, min_size=1, max_size=20))
def test_a_float_and_an_array_element_wrap_to_the_same_bits(values: list[float]) -> None:
    arr = wrap_angle(np.array(values))
    assert arr.dtype == np.float64 and arr.shape == (len(values),)
    assert [wrap_angle(v) for v in values] == arr.tolist()


def test_the_ends_of_the_range() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == -math.pi / 2
    assert wrap_angle(np.float64(4.0)) == 4.0 - 2.0 * math.pi  # np.float64 is a float
    assert wrap_angle(np.zeros((2, 3))).shape == (2, 3)
