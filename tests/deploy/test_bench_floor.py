"""insetnav bench floor: a real echo answers every 100 Hz message, a real agent the ones it
reads (newest-only), and both are costed."""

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
        # the echo answers each ping; the agent answers the newest pose it reads, so a loaded
        # machine (load 10 on 2 cores) overwrites some unread ones in its newest-only inbox
        if role == "floor":
            assert row["answers"] == row["messages"], role
        else:
            assert 0.5 * row["messages"] <= row["answers"] <= row["messages"], role
        assert row["cpu_us_per_message"] > 0
    assert out["runtime_us_per_pose_cycle"] > 0
