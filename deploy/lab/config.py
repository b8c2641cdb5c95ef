"""``insetnav lab-config``: a secured router config and one client config per user.

Writes into ``--out DIR``::

    router.json5        the router (``insetnav router --config``; zenohd reads it too)
    users.txt           user:password dictionary, read by the router only (mode 0600)
    ca.pem              the lab CA (every side checks the other against it)
    router.pem/.key     the router's TLS identity
    clients/USER/       per user: client.json5, cert.pem, key.pem, ca.pem (copy to its host)

Users: per robot ``ID`` (its agent) and ``ID-ros2`` (its ROS 2 bridge), then ``sim``,
``mocap``, ``operator`` and ``human-HID`` per ``--humans``. Every link is mutual TLS and
every user also authenticates with a password; the ACL (:mod:`deploy.lab.acl`) matches a
user only when name and certificate agree. The router also caps the rate and size of
every robot's scan and pose per client link (:class:`deploy.lab.acl.FloodLimits`,
``--max-scan-hz``/``--max-pose-hz``, 0 = no cap). Clients wait for the router for ever and
retry every 0.2-1 s, also after losing it (a Pi may boot before the mocap PC).
"""

from __future__ import annotations

import argparse
import json
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deploy.errors import LabConfigError
from deploy.lab.acl import (
    ROLE_TOOLS,
    FloodLimits,
    Principal,
    access_control,
    flood_limits,
    lab_principals,
)
from deploy.lab.certs import new_authority
from schemas.connect import RETRY
from schemas.errors import UsageError
from schemas.keys import KeySpace

__all__ = ["DEFAULT_LIMITS", "LabLayout", "client_config", "register", "router_config", "run",
           "write_lab"]


#: the router's caps on robot inputs unless told otherwise (frozen, so safe to share)
DEFAULT_LIMITS = FloodLimits()


@dataclass(frozen=True)
class LabLayout:
    """Where the router listens, which address clients dial, where files live on each host."""

    listen: str = "tls/0.0.0.0:7447"
    router_host: str = "127.0.0.1"
    port: int = 7447
    router_dir: str | None = None   # path of the files on the router host (default: --out)
    client_dir: str | None = None   # path of a user's folder on its host (default: --out/...)

    @property
    def connect(self) -> str:
        host = f"[{self.router_host}]" if ":" in self.router_host else self.router_host
        return f"tls/{host}:{self.port}"


def _common(mode: str) -> dict[str, Any]:
    return {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # the advanced publisher (latched goals and e-stops) needs timestamps on every node
        "timestamping": {"enabled": True},
    }


def router_config(layout: LabLayout, principals: Sequence[Principal], files: str,
                  ns: str, limits: FloodLimits | None = None) -> dict[str, Any]:
    """The router's config; ``files`` is the folder of its certificates and users.txt.

    ``limits`` (None: no caps) bound the robots' scans and poses per client link.
    """
    config = _common("router")
    config.update({
        "listen": {"endpoints": [layout.listen]},
        "connect": {"endpoints": []},
        "transport": {
            "link": {
                "protocols": ["tls"],  # no plain tcp next to the TLS listener
                "tls": {
                    "root_ca_certificate": f"{files}/ca.pem",
                    "listen_certificate": f"{files}/router.pem",
                    "listen_private_key": f"{files}/router.key",
                    "enable_mtls": True,
                    "close_link_on_expiration": True,
                },
            },
            "auth": {"usrpwd": {"dictionary_file": f"{files}/users.txt"}},
            "shared_memory": {"enabled": False},  # see schemas.connect.SHARED_MEMORY_OFF
        },
        "access_control": access_control(principals, ns),
    })
    if limits is not None:
        robots = [p.user for p in principals if p.role == "agent"]
        config.update(flood_limits(KeySpace(ns), robots, limits))
    return config


def client_config(layout: LabLayout, user: str, password: str, files: str) -> dict[str, Any]:
    """A client's config; ``files`` is the folder of its cert.pem, key.pem and ca.pem."""
    config = _common("client")
    config.update({
        # wait for the router for ever, and come back fast when it restarts
        "connect": {"endpoints": [layout.connect], "timeout_ms": -1, "retry": dict(RETRY)},
        "listen": {"endpoints": []},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": f"{files}/ca.pem",
                    "connect_certificate": f"{files}/cert.pem",
                    "connect_private_key": f"{files}/key.pem",
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                },
            },
            "auth": {"usrpwd": {"user": user, "password": password}},
            "shared_memory": {"enabled": False},  # see schemas.connect.SHARED_MEMORY_OFF
        },
    })
    return config


def _write_private(path: Path, text: str) -> None:
    path.write_text(text)
    path.chmod(0o600)


def write_lab(out: Path, keys: KeySpace, robots: Sequence[str], layout: LabLayout,
              tools: Sequence[str] = ROLE_TOOLS, humans: Sequence[str] = (),
              limits: FloodLimits | None = DEFAULT_LIMITS) -> dict[str, Path]:
    """Write every file of a lab into ``out``; return user -> its client config path."""
    principals = lab_principals(keys, robots, tools, humans)
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()
    authority = new_authority()
    hosts = tuple(dict.fromkeys([layout.router_host, "localhost", "127.0.0.1"]))
    (out / "ca.pem").write_bytes(authority.cert_pem)
    authority.server("insetnav-router", hosts).write(out / "router.pem", out / "router.key")
    passwords = {p.user: secrets.token_urlsafe(24) for p in principals}
    _write_private(out / "users.txt", "".join(f"{u}:{pw}\n" for u, pw in passwords.items()))
    router_files = layout.router_dir or str(out)
    (out / "router.json5").write_text(
        "// insetnav lab router: generated by `insetnav lab-config`; ACL default deny\n"
        + json.dumps(router_config(layout, principals, router_files, keys.ns, limits),
                     indent=2) + "\n")
    written: dict[str, Path] = {}
    for p in principals:
        folder = out / "clients" / p.user
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "ca.pem").write_bytes(authority.cert_pem)
        authority.client(p.user).write(folder / "cert.pem", folder / "key.pem")
        files = f"{layout.client_dir}/{p.user}" if layout.client_dir else str(folder)
        config = client_config(layout, p.user, passwords[p.user], files)
        _write_private(folder / "client.json5",
                       f"// insetnav client {p.user} (role {p.role})\n"
                       + json.dumps(config, indent=2) + "\n")
        written[p.user] = folder / "client.json5"
    return written


def _ids(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "lab-config", help="write a secured router config (TLS, passwords, ACL) and clients")
    parser.add_argument("--robots", required=True, metavar="ID,ID,...", help="robot ids")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--namespace", "-n", default="insetnav", help="key-space prefix NS")
    parser.add_argument("--router-host", default="127.0.0.1",
                        help="name or address clients dial (in the router certificate)")
    parser.add_argument("--port", type=int, default=7447, help="router TLS port")
    parser.add_argument("--listen", default=None,
                        help="router listen endpoint (default tls/0.0.0.0:PORT)")
    parser.add_argument("--tools", default=",".join(ROLE_TOOLS),
                        help=f"operator-side users to create (default {','.join(ROLE_TOOLS)})")
    parser.add_argument("--humans", default="", metavar="ID,...",
                        help="teleop humans (user human-ID)")
    parser.add_argument("--router-dir", default=None,
                        help="where the router's files will live on its host (default --out)")
    parser.add_argument("--client-dir", default=None,
                        help="where clients/USER folders will live on their hosts "
                             "(e.g. /etc/insetnav; default --out/clients)")
    defaults = DEFAULT_LIMITS
    parser.add_argument("--max-scan-hz", type=float, default=defaults.scan_hz, metavar="HZ",
                        help="router cap per client link on each robot's scan rate "
                             f"(default {defaults.scan_hz:g}; 0 = no cap)")
    parser.add_argument("--max-pose-hz", type=float, default=defaults.pose_hz, metavar="HZ",
                        help="router cap per client link on each robot's pose rate "
                             f"(default {defaults.pose_hz:g}; 0 = no cap)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        if not 0 < args.port < 65536:
            raise LabConfigError(f"--port {args.port} is not a TCP port")
        layout = LabLayout(listen=args.listen or f"tls/0.0.0.0:{args.port}",
                           router_host=args.router_host, port=args.port,
                           router_dir=args.router_dir, client_dir=args.client_dir)
        limits = FloodLimits(scan_hz=args.max_scan_hz, pose_hz=args.max_pose_hz)
        written = write_lab(args.out, KeySpace(args.namespace), _ids(args.robots), layout,
                            tools=_ids(args.tools), humans=_ids(args.humans), limits=limits)
    except (LabConfigError, ValueError, OSError) as err:
        raise UsageError(str(err)) from err
    print(f"router: insetnav router --config {args.out / 'router.json5'}")
    for user, path in written.items():
        print(f"{user:>16}: --zenoh-config {path}")
    return 0
