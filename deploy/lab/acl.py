"""The lab router's access control: who may read and write which keys (pure: dicts only).

``default_permission`` is ``deny``; every role gets explicit allow rules and nothing else.
Flows are seen from the router: a client's put or declaration is *ingress*, what the
router sends on to a client (samples, replies, liveliness tokens, the declarations a
publisher needs to know someone listens) is *egress*. Zenoh matches a rule only when the
rule's key expression *includes* the message's, so an agent's wildcard subscription to
``NS/robot/*/scan`` matches no rule of a robot and is refused.

Latched keys (goals, e-stops) travel through zenoh-ext's advanced publisher/subscriber,
which also use ``KEY/@adv/**`` (cache queryable, history query, publisher-detection
liveliness tokens); verbatim ``@adv`` chunks are matched by no wildcard, so those keys are
listed explicitly.

Floods: a client allowed to write a robot's input (the sim, the mocap bridge, a robot's
ROS 2 bridge) can still flood it. :func:`flood_limits` bounds at the router what any one
client may push into, and what any one client receives of, each robot's scan and pose: a
rate (zenoh ``downsampling``) and a size (``low_pass_filter``, larger than any valid
message). The ACL alone drops a flood from a client with no rights on the key.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from deploy.errors import LabConfigError
from schemas.keys import KeySpace, validate_id

__all__ = ["ROLE_TOOLS", "FloodLimits", "Grant", "Principal", "access_control", "flood_limits",
           "lab_principals"]

#: message kinds of zenoh 1.x's ACL, split by who originates them
_READ_IN: Final = ("declare_subscriber",)
_READ_OUT: Final = ("put", "delete")
_WRITE_IN: Final = ("put", "delete")
_WRITE_OUT: Final = ("declare_subscriber",)
_ADV_READ_IN: Final = ("declare_subscriber", "query", "declare_liveliness_subscriber",
                       "liveliness_query")
_ADV_READ_OUT: Final = ("put", "delete", "reply", "liveliness_token")
_ADV_WRITE_IN: Final = ("put", "delete", "declare_queryable", "reply", "liveliness_token")
_ADV_WRITE_OUT: Final = ("query", "declare_subscriber", "declare_liveliness_subscriber",
                         "liveliness_query")

#: operator-side tools that get a user and a client config besides the robots
ROLE_TOOLS: Final = ("sim", "mocap", "operator")


@dataclass(frozen=True)
class Grant:
    """What one principal may do. Every entry is a key expression."""

    read: tuple[str, ...] = ()
    write: tuple[str, ...] = ()
    read_latched: tuple[str, ...] = ()
    write_latched: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()          # liveliness tokens it may declare
    watch: tuple[str, ...] = ()           # liveliness it may subscribe to / query


@dataclass(frozen=True)
class Principal:
    """One zenoh user (also its certificate's common name) and its grant."""

    user: str
    role: str
    grant: Grant = field(default_factory=Grant)


def _adv(keys: Iterable[str]) -> list[str]:
    return [f"{k}/@adv/**" for k in keys]


def _rule(rule_id: str, flow: str, messages: Sequence[str], key_exprs: Sequence[str]
          ) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": list(key_exprs)}


def _rules(user: str, grant: Grant, ns: str) -> list[dict[str, Any]]:
    # A publisher sends only while it knows of a matching subscriber, and a subscription
    # such as the sim's NS/robot/*/cmd_vel or a recorder's NS/** is included in no key of
    # a robot: writers must be told of every subscription in the namespace. A declaration
    # carries no data, and what may be put stays limited by the ingress rules.
    seen_subs = [f"{ns}/**"]
    latched_read = [*grant.read_latched, *_adv(grant.read_latched)]
    latched_write = [*grant.write_latched, *_adv(grant.write_latched)]
    specs: list[tuple[str, str, Sequence[str], Sequence[str]]] = [
        ("read-in", "ingress", _READ_IN, grant.read),
        ("read-out", "egress", _READ_OUT, grant.read),
        ("write-in", "ingress", _WRITE_IN, grant.write),
        ("write-out", "egress", _WRITE_OUT, seen_subs if grant.write else ()),
        ("latched-read-in", "ingress", _ADV_READ_IN, latched_read),
        ("latched-read-out", "egress", _ADV_READ_OUT, latched_read),
        ("latched-write-in", "ingress", _ADV_WRITE_IN, latched_write),
        ("latched-write-out", "egress", _ADV_WRITE_OUT, latched_write),
        ("latched-write-subs", "egress", _WRITE_OUT, seen_subs if latched_write else ()),
        ("token-in", "ingress", ("liveliness_token",), grant.tokens),
        ("token-out", "egress", ("declare_liveliness_subscriber", "liveliness_query"),
         grant.tokens),
        ("watch-in", "ingress", ("declare_liveliness_subscriber", "liveliness_query"),
         grant.watch),
        ("watch-out", "egress", ("liveliness_token", "reply"), grant.watch),
    ]
    return [_rule(f"{user}/{name}", flow, messages, list(dict.fromkeys(key_exprs)))
            for name, flow, messages, key_exprs in specs if key_exprs]


def access_control(principals: Sequence[Principal], ns: str) -> dict[str, Any]:
    """The ``access_control`` section: deny by default, one subject and policy per user.

    A subject requires both the user name (password authentication) and the certificate
    common name (mutual TLS) of the same identity.
    """
    users = [p.user for p in principals]
    if len(set(users)) != len(users):
        raise LabConfigError(f"duplicate user names in {users}")
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for p in principals:
        own = _rules(p.user, p.grant, ns)
        rules.extend(own)
        subjects.append({"id": p.user, "usernames": [p.user], "cert_common_names": [p.user]})
        policies.append({"id": p.user, "rules": [r["id"] for r in own], "subjects": [p.user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _robot(keys: KeySpace, rid: str) -> list[Principal]:
    agent = Grant(
        read=(keys.robot_scan(rid), keys.robot_pose(rid)),
        read_latched=(keys.robot_goal(rid), keys.robot_estop(rid), keys.estop()),
        write=(keys.robot_cmd_vel(rid), keys.robot_plan(rid), keys.robot_status(rid)),
        tokens=(keys.alive("agent", rid),),
    )
    bridge = Grant(
        read=(keys.robot_cmd_vel(rid),),
        read_latched=(keys.robot_estop(rid), keys.estop()),
        write=(keys.robot_scan(rid),),
        tokens=(keys.alive("ros2-bridge", rid),),
    )
    return [Principal(rid, "agent", agent), Principal(f"{rid}-ros2", "ros2-bridge", bridge)]


def _tool(keys: KeySpace, role: str) -> Principal:
    ns, anyr = keys.ns, "*"
    if role == "sim":
        grant = Grant(
            read=(keys.robot_cmd_vel(anyr), keys.human_cmd_vel(anyr), keys.robot_plan(anyr)),
            read_latched=(keys.estop(), keys.robot_estop(anyr)),
            write=(keys.robot_scan(anyr), keys.mocap_frame(), keys.sim_state(),
                   keys.sim_events(), keys.sim_clock(), f"{ns}/sim/status"),
            tokens=(keys.alive("sim", "world"),),
            watch=(keys.alive("agent", anyr),),
        )
    elif role == "mocap":
        grant = Grant(read=(keys.mocap_frame(),),
                      write=(keys.robot_pose(anyr), f"{ns}/mocap/status"),
                      tokens=(keys.alive("mocap", "bridge"),))
    elif role == "operator":
        # goals and e-stops, and read-only monitoring of everything (status, recorder, viewer)
        grant = Grant(
            read=(f"{ns}/**",),
            write_latched=(keys.robot_goal(anyr), keys.robot_estop(anyr), keys.estop()),
            read_latched=(keys.robot_goal(anyr), keys.robot_estop(anyr), keys.estop()),
            tokens=(keys.alive("operator", anyr),),
            watch=(f"{ns}/alive/**",),
        )
    elif role.startswith("human:"):
        hid = validate_id(role.split(":", 1)[1])
        return Principal(f"human-{hid}", "human", Grant(
            write=(keys.human_cmd_vel(hid),), tokens=(keys.alive("human", hid),)))
    else:
        raise LabConfigError(f"unknown role {role!r}; one of {ROLE_TOOLS} or human:ID")
    return Principal(role, role, grant)


def lab_principals(keys: KeySpace, robots: Sequence[str], tools: Sequence[str] = ROLE_TOOLS,
                   humans: Sequence[str] = ()) -> list[Principal]:
    """Every user of a lab: per robot its agent and its ROS 2 bridge, then the tools."""
    if not robots:
        raise LabConfigError("at least one robot id is needed")
    out: list[Principal] = []
    for rid in robots:
        try:
            out.extend(_robot(keys, validate_id(rid)))
        except ValueError as err:
            raise LabConfigError(str(err)) from err
    users = {p.user for p in out}
    taken = sorted(users & set(tools) | {r for r in robots if f"{r}-ros2" in robots})
    if taken:
        # a robot named like a tool's user would share its password file entry and subject
        raise LabConfigError(f"robot ids {taken} clash with the users of the tools "
                             f"{list(tools)} or of another robot's ROS 2 bridge (ID-ros2)")
    out.extend(_tool(keys, role) for role in tools)
    out.extend(_tool(keys, f"human:{hid}") for hid in humans)
    return out


@dataclass(frozen=True)
class FloodLimits:
    """Per robot input key: the highest rate (Hz, 0 = no cap) and the largest payload (bytes).

    Zenoh's downsampling keeps at most one message per ``1/rate`` seconds and key rule on
    each client link, in and out of the router. The defaults sit far above the sensors
    (LDS-02: 5-6 Hz, Vicon: 100 Hz), because lockstep runs through this router (the
    netns check, the lab tests) step faster than real time: about 9x here, i.e. ~45 Hz
    scans and ~180 Hz poses per robot. A lab running only in real time can go lower
    (``--max-scan-hz 20 --max-pose-hz 250``). The sizes are above the largest valid
    message (4096 beams: 17 kB; a pose: 340 bytes).
    """

    scan_hz: float = 100.0
    pose_hz: float = 1000.0
    scan_bytes: int = 32768
    pose_bytes: int = 1024

    def __post_init__(self) -> None:
        for name in ("scan_hz", "pose_hz", "scan_bytes", "pose_bytes"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 <= value < float("inf")):
                raise LabConfigError(f"flood limit {name} must be >= 0, got {value!r}")


def flood_limits(keys: KeySpace, robots: Sequence[str], limits: FloodLimits
                 ) -> dict[str, list[dict[str, Any]]]:
    """The ``downsampling`` and ``low_pass_filter`` sections for the robots' scan and pose.

    One rule per robot and key, not ``NS/robot/*/scan``: a rule's rate is shared by every
    key it matches on a link, and the sim sends every robot's scan on one link.
    """
    rules = []
    for rid in robots:
        if limits.scan_hz > 0:
            rules.append({"key_expr": keys.robot_scan(rid), "freq": float(limits.scan_hz)})
        if limits.pose_hz > 0:
            rules.append({"key_expr": keys.robot_pose(rid), "freq": float(limits.pose_hz)})
    downsampling = ([{"id": "robot-inputs", "flows": ["ingress", "egress"],
                      "messages": ["put"], "rules": rules}] if rules else [])
    sizes = [("scan", keys.robot_scan("*"), limits.scan_bytes),
             ("pose", keys.robot_pose("*"), limits.pose_bytes)]
    low_pass = [{"id": f"robot-{name}-size", "flows": ["ingress", "egress"],
                 "messages": ["put"], "key_exprs": [key], "size_limit": int(size)}
                for name, key, size in sizes if size > 0]
    return {"downsampling": downsampling, "low_pass_filter": low_pass}
