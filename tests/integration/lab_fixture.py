"""A secured lab router on loopback, shared by the lab and security tests.

:func:`running_lab` writes a lab with ``insetnav lab-config``'s generator (mutual TLS,
passwords, ACL with default deny, optional flood limits), starts ``insetnav router`` on it
as a real process and yields a :class:`Lab` that hands out each user's client config.
"""

from __future__ import annotations

import json
import socket
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import zenoh

from deploy.lab.acl import FloodLimits
from deploy.lab.config import LabLayout, write_lab
from schemas.connect import free_port
from schemas.keys import KeySpace

from .conftest import Children

__all__ = ["Collect", "Lab", "running_lab", "settle", "wait_listening"]

#: ms: how long a test's own lab client waits for a router before giving up; a client
#: the router refuses (wrong password, no certificate) keeps retrying until then
CLIENT_TIMEOUT_MS = 10_000
EDITED_TIMEOUT_MS = 4_000


class Lab:
    """The files of a running lab router: one client config per user."""

    def __init__(self, root: Path, port: int, clients: dict[str, Path]) -> None:
        self.root = root
        self.port = port
        self.clients = clients

    def config(self, user: str) -> zenoh.Config:
        """``user``'s client config, bounded to wait at most 10 s (a test must not hang)."""
        config = zenoh.Config.from_file(str(self.clients[user]))
        config.insert_json5("connect/timeout_ms", str(CLIENT_TIMEOUT_MS))
        return config

    def body(self, user: str) -> dict:
        """The JSON5 body of ``user``'s client config, as a dict."""
        text = self.clients[user].read_text()
        return json.loads("\n".join(line for line in text.splitlines()
                                     if not line.startswith("//")))

    def edited(self, user: str, edit: Callable[[dict], None],
               timeout_ms: int = EDITED_TIMEOUT_MS) -> zenoh.Config:
        """The client config of ``user`` changed by ``edit`` (a dict of the JSON5 body);
        it waits at most ``timeout_ms`` for the router to let it in."""
        body = self.body(user)
        body["connect"]["timeout_ms"] = timeout_ms
        edit(body)
        return zenoh.Config.from_json5(json.dumps(body))


def wait_listening(port: int, proc: subprocess.Popen, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"router exited with {proc.returncode}")
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"router not listening on {port}")


@contextmanager
def running_lab(root: Path, ns: str, robots: Sequence[str], limits: FloodLimits | None,
                humans: Sequence[str] = ()) -> Iterator[Lab]:
    """A lab router process on a free loopback TLS port, stopped on exit."""
    port = free_port()
    layout = LabLayout(listen=f"tls/127.0.0.1:{port}", router_host="127.0.0.1", port=port)
    clients = write_lab(root / "cfg", KeySpace(ns), robots, layout, humans=humans,
                        limits=limits)
    group = Children(root)
    try:
        router = group.start("router", "router", "--config", str(root / "cfg/router.json5"))
        wait_listening(port, router)
        yield Lab(root, port, clients)
    finally:
        group.stop_all()


class Collect:
    """Keys of the samples a subscriber got."""

    def __init__(self) -> None:
        self.keys: list[str] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        self.keys.append(str(sample.key_expr))


def settle(s: float = 0.8) -> None:
    time.sleep(s)  # declarations reach the router and come back before we put
