"""The suite's Hypothesis profile: the same examples on every run.

A property test that draws new examples each run can fail on one rare draw in a hundred
runs, which in CI blocks a landing for a bug the change did not make (it happened: a
pursuit target a subnormal distance away, test_agent_decoupled.py). So by default every
test draws the examples seeded by its own name (``derandomize``), and a failure reproduces
on every machine. ``HYPOTHESIS_PROFILE=explore pytest`` draws new ones, to look for what
the fixed set misses; a failure found that way belongs in the test as an ``@example``.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
