"""Bad command lines, scenario, parameter and config files: exit 2, the bad thing named on
stderr, no traceback, quickly, and nothing started (no child left, no port listening, no run
folder or recording written).

Every case runs ``python -m deploy.cli ...`` as a subprocess; they run a few at a time (one
fixture, before the first assertion) so that the many interpreter start-ups overlap.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from schemas.connect import free_port

REPO = Path(__file__).resolve().parents[2]
TOKEN = f"clibad{uuid.uuid4().hex[:8]}"  # in every namespace and file name used here
#: a loaded 2-core machine starts an interpreter in 1-10 s; a started session waits for its
#: router for ever (the run is cut at 120 s)
QUICK_S = 60.0


VALID_WORLD = '[world]\nbounds = [-2.0, -2.0, 2.0, 2.0]\n'
ROBOT = '[[robots]]\nid = "r1"\nstart = [0.0, 0.0, 0.0]\ngoal = [1.0, 0.0]\n'
FILES = {
    "unknown.toml": f'name = "x"\nbogus = 1\n{VALID_WORLD}{ROBOT}',
    "nested_unknown.toml": f'name = "x"\n{VALID_WORLD}[sensor]\nbeamz = 3\n{ROBOT}',
    "malformed.toml": 'name = "x\n',
    "badvalue.toml": f'name = "x"\n[world]\nbounds = [0.0, 0.0, -1.0, 1.0]\n{ROBOT}',
    "agent_unknown.toml": f'name = "x"\n{VALID_WORLD}[agent]\nv_maxx = 1.0\n{ROBOT}',
    "params_unknown.toml": "v_maxx = 1.0\n",
    "params_bad.toml": "v_max = -1.0\n",
    "params_malformed.toml": "v_max = \n",
    "zenoh_bad.json5": '{ mode: "client", connect: [ }',
    "scan_unknown.json": '{"angle_min": 0.0, "angle_increment": 0.5, "ranges": [1.0], "x": 1}',
    "scan_good.json": '{"angle_min": 0.0, "angle_increment": 0.5, "ranges": [1.0, 2.0]}',
    "existing.mcap": "not a recording\n",
    "good.toml": f'name = "x"\n{VALID_WORLD}{ROBOT}',
}


@dataclass(frozen=True)
class Case:
    """``argv`` with ``{d}`` for the files' folder, ``{p}`` a free port, ``{n}`` a namespace;
    ``names`` must all appear in the error; ``port``: that port must not be listening after;
    ``absent``: a path (under ``{d}``) that must not exist after."""

    argv: str
    names: tuple[str, ...]
    port: bool = False
    absent: str | None = None


UP = "up {d}/%s --headless --no-record --port {p} --namespace {n} --out {d}/run_{n}"
CASES: dict[str, Case] = {
    # insetnav up: scenario files, its own flags, the [agent] table
    "up-unknown-key": Case(UP % "unknown.toml", ("unknown.toml", "bogus", "unknown key"),
                           port=True, absent="run_{n}"),
    "up-unknown-nested-key": Case(UP % "nested_unknown.toml", ("sensor", "beamz"),
                                  port=True, absent="run_{n}"),
    "up-malformed-toml": Case(UP % "malformed.toml", ("malformed.toml", "TOML"), port=True,
                              absent="run_{n}"),
    "up-bad-value": Case(UP % "badvalue.toml", ("world", "bounds"), port=True,
                         absent="run_{n}"),
    "up-missing-file": Case(UP % "missing.toml", ("missing.toml",), port=True,
                            absent="run_{n}"),
    "up-agent-unknown-key": Case(UP % "agent_unknown.toml", ("[agent]", "v_maxx"),
                                 port=True, absent="run_{n}"),
    "up-timeout-negative": Case("up --timeout -5 --port {p} --out {d}/run_{n}", ("--timeout",),
                                port=True, absent="run_{n}"),
    "up-agents-zero": Case("up --agents 0 --port {p}", ("--agents",), port=True),
    "up-seed-negative": Case("up --seed -1 --port {p}", ("--seed",), port=True),
    "up-port": Case("up --port 70000", ("--port",)),
    "up-namespace": Case("up --namespace 'a b' --port {p}", ("--namespace",), port=True),
    "up-out-is-a-file": Case("up --port {p} --out {d}/existing.mcap", ("--out",), port=True),
    # insetnav sim
    "sim-unknown-key": Case("sim {d}/unknown.toml --namespace {n}", ("bogus", "unknown key")),
    "sim-malformed-toml": Case("sim {d}/malformed.toml", ("malformed.toml", "TOML")),
    "sim-start-timeout": Case("sim {d}/good.toml --start-timeout -1 --namespace {n}",
                              ("--start-timeout",)),
    # insetnav agent: parameters, numbers, the shared zenoh options
    "agent-id": Case("agent --id 'r 1' --namespace {n}", ("invalid id",)),
    "agent-params-unknown-key": Case("agent --id r1 --params {d}/params_unknown.toml",
                                     ("params_unknown.toml", "v_maxx")),
    "agent-params-bad-value": Case("agent --id r1 --params {d}/params_bad.toml",
                                   ("params_bad.toml", "v_max")),
    "agent-params-malformed": Case("agent --id r1 --params {d}/params_malformed.toml",
                                   ("params_malformed.toml", "TOML")),
    "agent-goal-nan": Case("agent --id r1 --goal nan 0 --namespace {n}", ("--goal",)),
    "agent-clock-skew": Case("agent --id r1 --max-clock-skew -1", ("--max-clock-skew",)),
    "agent-zenoh-config-malformed": Case("agent --id r1 --zenoh-config {d}/zenoh_bad.json5",
                                         ("--zenoh-config", "zenoh_bad.json5")),
    "agent-zenoh-config-missing": Case("agent --id r1 --zenoh-config {d}/missing.json5",
                                       ("--zenoh-config", "missing.json5")),
    "agent-namespace": Case("agent --id r1 --namespace 'a b'", ("--namespace",)),
    "agent-connect": Case("agent --id r1 --connect nowhere", ("--connect", "nowhere")),
    # insetnav mocap
    "mocap-source": Case("mocap --source telepathy --namespace {n}", ("--source",)),
    "mocap-map": Case("mocap --map tb3_1", ("--map",)),
    "mocap-rate": Case("mocap --rate -1", ("--rate",)),
    "mocap-noise-nan": Case("mocap --noise-std nan", ("--noise-std",)),
    "mocap-seed": Case("mocap --seed -3", ("--seed",)),
    "mocap-replay-missing": Case("mocap --source replay:{d}/missing.mcap", ("missing.mcap",)),
    # insetnav router
    "router-config-malformed": Case("router --config {d}/zenoh_bad.json5",
                                    ("--config", "zenoh_bad.json5")),
    "router-config-missing": Case("router --config {d}/missing.json5", ("--config",)),
    "router-listen": Case("router --listen tcp/127.0.0.1:99999", ("--listen",)),
    # operator commands
    "goal-nan": Case("goal r1 nan 2 --namespace {n}", ("x",)),
    "goal-tolerance": Case("goal r1 1 2 --tolerance -1", ("--tolerance",)),
    "stop-id": Case("stop 'r 1'", ("invalid id",)),
    "stop-reason": Case("stop --reason " + "x" * 1100, ("--reason",)),
    "status-wait": Case("status --wait nan", ("--wait",)),
    # insetnav plan
    "plan-scan-unknown-key": Case("plan --scan {d}/scan_unknown.json --goal 1 0",
                                  ("unknown key", "x")),
    "plan-params-unknown-key": Case(
        "plan --scan {d}/scan_good.json --goal 1 0 --params {d}/params_unknown.toml",
        ("v_maxx",)),
    "plan-goal-nan": Case("plan --scan {d}/scan_good.json --goal nan 0", ("goal",)),
    # recorder, viewer, report
    "record-scenario-unknown-key": Case(
        "record --out {d}/rec_{n}.mcap --scenario {d}/unknown.toml", ("bogus",),
        absent="rec_{n}.mcap"),
    "record-out-exists": Case("record --out {d}/existing.mcap", ("--out", "--force")),
    "record-out-uncreatable": Case("record --out {d}/existing.mcap/sub/x.mcap", ("--out",)),
    "viz-port": Case("viz --port 0", ("--port",)),
    "viz-scenario-unknown-key": Case("viz --port {p} --scenario {d}/unknown.toml", ("bogus",),
                                     port=True),
    "report-missing": Case("report {d}/missing_run", ("missing_run",)),
    # insetnav ros2-bridge
    "ros2-bridge-robot": Case("ros2-bridge --robot 'r 1'", ("invalid id",)),
    "ros2-bridge-cmd-timeout": Case("ros2-bridge --robot r1 --cmd-timeout -1",
                                    ("--cmd-timeout",)),
    "ros2-bridge-range": Case("ros2-bridge --robot r1 --range-min 5 --range-max 1",
                              ("range_min",)),
    "ros2-bridge-ros-connect": Case("ros2-bridge --robot r1 --ros-connect nowhere",
                                    ("--ros-connect",)),
    # insetnav lab-config
    "lab-config-robots": Case("lab-config --robots 'a b' --out {d}/lab_{n}", ("invalid id",),
                              absent="lab_{n}"),
    # insetnav human
    "human-radius": Case("human --id h1 --script {d}/missing.txt --radius -1", ("--radius",)),
    "human-script-missing": Case("human --id h1 --script {d}/missing.txt", ("missing.txt",)),
    "human-spawn": Case("human --id h1 --script {d}/missing.txt --spawn nan 0 0",
                        ("--spawn",)),
    # insetnav bench
    "bench-unknown": Case("bench telepathy", ("bench",)),
    "bench-crowd-duration": Case("bench crowd --duration -1", ("--duration",)),
    "bench-latency-port": Case("bench latency --port 70000", ("--port",)),
    "bench-perception-params": Case("bench perception --params '{{bad'", ("--params",)),
}


#: subcommands that join a session as zenoh clients
_CLIENTS = {"agent", "sim", "mocap", "goal", "stop", "status", "record", "viz", "ros2-bridge",
            "human"}


@dataclass(frozen=True)
class Outcome:
    code: int
    stdout: str
    stderr: str
    seconds: float
    port: int
    namespace: str


def _run(case: Case, folder: Path, index: int) -> Outcome:
    import shlex

    port, namespace = free_port(), f"{TOKEN}_{index}"
    argv = shlex.split(case.argv.format(d=folder, p=port, n=namespace))
    if argv[0] in _CLIENTS and not {"--connect", "--zenoh-config"} & set(argv):
        # should the check not hold, connect to nobody rather than to a session on 7447
        argv += ["--connect", f"tcp/127.0.0.1:{port}"]
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_CONFIG"}
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "deploy.cli", *argv], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=120)
    return Outcome(result.returncode, result.stdout, result.stderr,
                   time.monotonic() - started, port, namespace)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> tuple[Path, dict[str, Outcome]]:
    folder = tmp_path_factory.mktemp(TOKEN)
    for name, text in FILES.items():
        (folder / name).write_text(text)
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {cid: pool.submit(_run, case, folder, i)
                   for i, (cid, case) in enumerate(CASES.items())}
        return folder, {cid: f.result() for cid, f in futures.items()}


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.5)
        return sock.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_input_exits_2_naming_it_and_starts_nothing(case_id: str, outcomes) -> None:
    folder, results = outcomes
    case, out = CASES[case_id], results[case_id]
    message = out.stderr
    everything = out.stdout + out.stderr
    assert out.code == 2, everything
    assert "Traceback" not in everything, everything
    for name in case.names:
        assert name in message, (name, message)
    assert message.strip().splitlines()[-1].startswith("insetnav") or "usage:" in message
    assert out.seconds < QUICK_S
    if case.port:
        assert not _listening(out.port)
    if case.absent is not None:
        assert not (folder / case.absent.format(n=out.namespace)).exists()


def test_no_process_of_these_cases_is_left(outcomes) -> None:
    folder, _ = outcomes
    left = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if TOKEN in cmdline or str(folder) in cmdline:
            left.append(cmdline)
    assert not left


def test_an_unreachable_router_is_a_clear_run_time_error_not_bad_input() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "status", "--wait", "0", "--connect",
         f"tcp/127.0.0.1:{free_port()}"], cwd=REPO, capture_output=True, text=True,
        timeout=60)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith("insetnav status: zenoh: ")
