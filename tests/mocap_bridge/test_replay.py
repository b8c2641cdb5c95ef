"""Replay of recorded mocap frames: CSV and MCAP files in, frames out, paced by a fake clock."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.writer import Writer

from mocap_bridge.errors import MocapError
from mocap_bridge.replay import ReplayError, ReplaySource, load_frames
from mocap_bridge.sources import parse_source_spec
from schemas.codec import encode
from schemas.messages import MocapBody, MocapFrame


def _frame(n: int, t: float, x: float) -> MocapFrame:
    return MocapFrame(stamp=t, frame_number=n, bodies=[
        MocapBody(name="tb3_1", x=x, y=-x, yaw=0.5),
        MocapBody(name="tb3_2", x=0.0, y=0.0, yaw=0.0, occluded=True)])


def test_csv_long_format_groups_rows_into_frames(tmp_path: Path):
    path = tmp_path / "frames.csv"
    path.write_text("stamp,frame_number,name,x,y,z,yaw,occluded\n"
                    "1.00,10,tb3_1,0.5,-0.5,0.1,0.5,0\n"
                    "1.00,10,tb3_2,0,0,0,0,true\n"
                    "1.01,11,tb3_1,0.6,-0.6,0.1,0.5,false\n")
    frames = load_frames(path)
    assert [(f.frame_number, f.stamp, len(f.bodies)) for f in frames] == [(10, 1.0, 2),
                                                                          (11, 1.01, 1)]
    assert frames[0].bodies[1].occluded and not frames[1].bodies[0].occluded
    assert frames[0].bodies[0].z == 0.1


def test_sim_trajectories_csv_replays_with_frames_numbered_by_stamp(tmp_path: Path):
    path = tmp_path / "trajectories.csv"
    path.write_text("t,id,x,y,yaw\n0.0000,r1,1.0,2.0,0.1\n0.0000,r2,3.0,4.0,0.2\n"
                    "0.0500,r1,1.1,2.0,0.1\n0.0500,r2,3.0,4.1,0.2\n")
    frames = load_frames(path)
    assert [(f.frame_number, f.stamp, [b.name for b in f.bodies]) for f in frames] == [
        (1, 0.0, ["r1", "r2"]), (2, 0.05, ["r1", "r2"])]


@pytest.mark.parametrize(("text", "needle"), [
    ("stamp,name,x,y\n1,a,0,0\n", "yaw"),
    ("stamp,name,x,y,yaw\n1,a,zero,0,0\n", ":2:"),
    ("stamp,name,x,y,yaw,occluded\n1,a,0,0,0,maybe\n", "occluded"),
    ("stamp,name,x,y,yaw\n1,a,nan,0,0\n", ":2:"),
    ("", "empty"),
])
def test_bad_csv_names_the_problem(tmp_path: Path, text: str, needle: str):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ReplayError, match=needle):
        load_frames(path)


def _write_mcap(path: Path, frames: list[MocapFrame], encoding: str) -> None:
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("insetnav/MocapFrame", "jsonschema" if encoding == "json"
                                        else "", b"{}" if encoding == "json" else b"")
        channel = writer.register_channel("insetnav/mocap/frame", encoding, schema)
        other = writer.register_channel("insetnav/robot/r1/pose", encoding, schema)
        for frame in frames:
            data = frame.model_dump_json().encode() if encoding == "json" else encode(frame)
            t = int(frame.stamp * 1e9)
            writer.add_message(channel, log_time=t, data=data, publish_time=t)
            writer.add_message(other, log_time=t, data=b"not a frame", publish_time=t)
        writer.finish()


@pytest.mark.parametrize("encoding", ["msgpack", "json"])
def test_mcap_frames_are_read_back_equal(tmp_path: Path, encoding: str):
    frames = [_frame(i, 2.0 + 0.01 * i, 0.1 * i) for i in range(1, 6)]
    path = tmp_path / "run.mcap"
    _write_mcap(path, frames, encoding)
    assert load_frames(path) == frames


def test_corrupt_mcap_is_refused(tmp_path: Path):
    path = tmp_path / "broken.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    with pytest.raises(ReplayError):
        load_frames(path)


class FakeClock:
    def __init__(self) -> None:
        self.now = 50.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_recorded_speed_hands_out_frames_when_due():
    frames = [_frame(i, 10.0 + 0.5 * i, 0.0) for i in range(4)]   # 0, 0.5, 1.0, 1.5 s
    clock = FakeClock()
    source = ReplaySource(frames, speed=1.0, clock=clock, sleep=clock.sleep)
    got = [f.frame_number for f in source.poll(0.1)]
    assert got == [0]
    got += [f.frame_number for f in source.poll(0.1)]  # sleeps 0.1, frame 1 not due yet
    assert got == [0] and clock.slept == [0.1]
    for _ in range(30):
        got += [f.frame_number for f in source.poll(0.2)]
    assert got == [0, 1, 2, 3] and source.finished
    assert clock.now == pytest.approx(51.5)


def test_double_speed_and_as_fast_as_possible():
    frames = [_frame(i, 0.5 * i, 0.0) for i in range(5)]
    clock = FakeClock()
    source = ReplaySource(frames, speed=2.0, clock=clock, sleep=clock.sleep)
    while not source.finished:
        source.poll(1.0)
    assert clock.now == pytest.approx(51.0)   # 2 s of recording in 1 s
    fast = ReplaySource(frames, speed=0.0, clock=clock, sleep=clock.sleep)
    assert fast.poll(1.0) == frames and fast.finished and clock.now == pytest.approx(51.0)


def test_source_specs():
    assert parse_source_spec("vicon-udp").port == 51001
    spec = parse_source_spec("vicon-udp:127.0.0.1:6000")
    assert (spec.kind, spec.host, spec.port) == ("vicon-udp", "127.0.0.1", 6000)
    assert parse_source_spec("vicon-udp:6001").host == "0.0.0.0"
    for bad in ("vicon-udp:0", "vicon-udp:x", "replay:/nonexistent.csv", "vicon", "sim:1"):
        with pytest.raises(MocapError):
            parse_source_spec(bad)
