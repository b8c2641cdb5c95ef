"""Mocap frames to poses: occlusion, mapping, ordering, noise."""

import numpy as np
import pytest

from mocap_bridge.convert import FrameFilter, frame_to_poses, parse_mapping
from mocap_bridge.errors import MappingError
from schemas.messages import MocapBody, MocapFrame


def _frame(n, t, bodies):
    return MocapFrame(stamp=t, frame_number=n, bodies=[MocapBody(**b) for b in bodies])


def test_occluded_bodies_are_skipped_not_zeroed():
    frame = _frame(1, 0.1, [dict(name="r1", x=1.0, y=2.0, yaw=0.5),
                            dict(name="r2", x=0.0, y=0.0, yaw=0.0, occluded=True)])
    poses = frame_to_poses(frame, None, 0.0, np.random.default_rng(0))
    assert [rid for rid, _ in poses] == ["r1"]
    _, pose = poses[0]
    assert (pose.x, pose.y, pose.yaw, pose.stamp) == (1.0, 2.0, 0.5, 0.1)


def test_mapping_renames_and_filters():
    frame = _frame(1, 0.1, [dict(name="tb3_1", x=1.0, y=2.0, yaw=0.0),
                            dict(name="wand", x=0.0, y=0.0, yaw=0.0)])
    poses = frame_to_poses(frame, parse_mapping(["tb3_1=r1"]), 0.0, np.random.default_rng(0))
    assert [rid for rid, _ in poses] == ["r1"]


@pytest.mark.parametrize("entries", [["tb3_1"], ["=r1"], ["a=r1", "b=r1"], ["a=bad id"]])
def test_bad_mappings_are_refused(entries):
    with pytest.raises(MappingError):
        parse_mapping(entries)


def test_repeated_and_out_of_order_frames_are_dropped():
    f = FrameFilter()
    assert f.accept(_frame(2, 0.2, []))
    assert not f.accept(_frame(2, 0.2, []))
    assert not f.accept(_frame(1, 0.1, []))
    assert f.accept(_frame(3, 0.3, []))
    assert f.dropped == 2


def test_noise_is_seeded_and_has_the_requested_spread():
    frame = _frame(1, 0.1, [dict(name="r1", x=0.0, y=0.0, yaw=0.0)])
    xs = [frame_to_poses(frame, None, 0.01, np.random.default_rng(s))[0][1].x
          for s in range(2000)]
    assert abs(np.std(xs) - 0.01) < 0.001
    a = frame_to_poses(frame, None, 0.01, np.random.default_rng(7))
    b = frame_to_poses(frame, None, 0.01, np.random.default_rng(7))
    assert a == b
