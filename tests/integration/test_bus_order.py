"""Samples on different keys enter an inbox in the order they arrived on the link.

sim_world's lockstep relies on it: an agent must see the scan sim_world sent before a frame
ahead of the pose the mocap bridge made from that frame (``SimNode._deliver_lockstep``).
zenoh-python's default runs each subscriber's callbacks on a Python thread of its own, which
reorders samples across keys; :func:`schemas.bus.open_bus` files them from zenoh's network
thread instead when asked (``open_bus(..., inline_callbacks=True)``, as the agent does).
"""

from __future__ import annotations

import time
from itertools import pairwise

from schemas.bus import Inbox, open_bus
from schemas.keys import KeySpace
from schemas.messages import Pose2D

from .conftest import client_config

N_PAIRS = 1500


def _drain_until(inbox: Inbox, want: int, timeout_s: float) -> list[tuple[str, float]]:
    got: list[tuple[str, float]] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        inbox.wait(0.05)
        got.extend((item.name, item.msg.stamp) for item in inbox.drain() if item.msg)
    return got


def test_samples_on_two_keys_are_drained_in_link_order(router):
    endpoint, _ = router
    keys = KeySpace("order")
    with open_bus(client_config(endpoint), keys, inline_callbacks=True) as rx, \
            open_bus(client_config(endpoint), keys) as tx:
        assert rx.inline_callbacks
        inbox = Inbox()
        # two keys, as an agent's scan and pose; keep every sample to see the whole order
        rx.subscribe(inbox, "order/a", Pose2D, "a", keep_every=4 * N_PAIRS)
        rx.subscribe(inbox, "order/b", Pose2D, "b", keep_every=4 * N_PAIRS)
        pub_a = tx.publisher("order/a", Pose2D, express=True)
        pub_b = tx.publisher("order/b", Pose2D, express=True)
        time.sleep(1.0)  # let the router learn the subscriptions
        got: list[tuple[str, float]] = []
        for i in range(N_PAIRS):
            pub_a.put(Pose2D(stamp=2.0 * i, x=0.0, y=0.0, yaw=0.0))
            pub_b.put(Pose2D(stamp=2.0 * i + 1.0, x=0.0, y=0.0, yaw=0.0))
            if i % 50 == 0:  # drain while samples still come, as a busy consumer does
                got.extend((item.name, item.msg.stamp) for item in inbox.drain() if item.msg)
        got += _drain_until(inbox, 2 * N_PAIRS - len(got), 5.0)
    stamps = [stamp for _, stamp in got]
    assert stamps, "nothing received"
    out_of_order = [(a, b) for a, b in pairwise(stamps) if b <= a]
    assert not out_of_order, f"{len(out_of_order)} samples overtaken, e.g. {out_of_order[:5]}"
