"""insetnav bench floor: a real echo and a real agent answer every 100 Hz message."""

from __future__ import annotations

import json

import pytest

from deploy.cli import main


@pytest.mark.integration
def test_every_message_is_answered_and_costed(capsys) -> None:
    assert main(["bench", "floor", "--seconds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for role in ("floor", "agent"):
        row = out[role]
        assert row["messages"] >= 90  # 1 s at 100 Hz
        # the echo answers each ping; the agent each pose with its command
        assert row["answers"] == row["messages"], role
        assert row["cpu_us_per_message"] > 0
    assert out["runtime_us_per_pose_cycle"] > 0
