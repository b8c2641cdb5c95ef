"""``insetnav lab-config``: the ACL it writes, judged by zenoh's own key matching, the
certificates, checked with ``cryptography``, and the files on disk."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.cli import main as cli_main
from deploy.errors import LabConfigError
from deploy.lab.acl import ROLE_TOOLS, access_control, lab_principals
from deploy.lab.config import LabLayout, write_lab
from schemas.keys import ROBOT_TOPICS, KeySpace

REPO = Path(__file__).resolve().parents[2]
KEYS = KeySpace("lab")


def allowed(acl: dict, user: str, flow: str, message: str, key: str) -> bool:
    """Zenoh's decision for one message: deny rules > allow rules > default (deny here)."""
    policy = next(p for p in acl["policies"] if user in p["subjects"])
    rules = [r for r in acl["rules"] if r["id"] in policy["rules"]]
    matching = [r for r in rules if flow in r["flows"] and message in r["messages"]
                and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"])]
    if any(r["permission"] == "deny" for r in matching):
        return False
    return bool(matching) or acl["default_permission"] == "allow"


def _acl(robots: list[str]) -> dict:
    return access_control(lab_principals(KEYS, robots), KEYS.ns)


ids = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", min_size=1,
              max_size=8).filter(lambda rid: rid not in ROLE_TOOLS)


@pytest.mark.parametrize("robots", [["tb3_1", "sim"], ["operator"], ["a", "a-ros2"]])
def test_robot_ids_that_clash_with_a_tools_user_are_refused(robots):
    with pytest.raises(LabConfigError, match="clash"):
        lab_principals(KEYS, robots)


@settings(max_examples=60, deadline=None)
@given(robots=st.lists(ids, min_size=2, max_size=5, unique=True))
def test_a_robot_touches_only_its_own_keys(robots):
    acl = _acl(robots)
    me, other = robots[0], robots[1]
    reads = {"scan", "pose", "goal", "estop"}
    writes = {"cmd_vel", "plan", "status"}
    for topic in sorted(ROBOT_TOPICS):
        mine, theirs = KEYS.robot(me, topic), KEYS.robot(other, topic)
        assert allowed(acl, me, "ingress", "declare_subscriber", mine) == (topic in reads)
        assert allowed(acl, me, "egress", "put", mine) == (topic in reads)
        assert allowed(acl, me, "ingress", "put", mine) == (topic in writes)
        for flow, message in (("ingress", "declare_subscriber"), ("egress", "put"),
                              ("ingress", "put"), ("ingress", "query"),
                              ("ingress", "declare_queryable")):
            assert not allowed(acl, me, flow, message, theirs), (flow, message, theirs)
    # wildcards over robots are refused: included in no rule of a robot
    assert not allowed(acl, me, "ingress", "declare_subscriber", "lab/robot/*/scan")
    assert not allowed(acl, me, "ingress", "declare_subscriber", "lab/**")
    # the fleet e-stop is read, never written; tokens only its own
    assert allowed(acl, me, "egress", "put", KEYS.estop())
    assert not allowed(acl, me, "ingress", "put", KEYS.estop())
    assert allowed(acl, me, "ingress", "liveliness_token", KEYS.alive("agent", me))
    assert not allowed(acl, me, "ingress", "liveliness_token", KEYS.alive("agent", other))
    assert not allowed(acl, me, "ingress", "put", KEYS.mocap_frame())
    assert not allowed(acl, me, "egress", "put", KEYS.sim_state())


def test_latched_keys_allow_the_advanced_subscriber_machinery_for_its_own_goal_only():
    acl = _acl(["tb3_1", "tb3_2"])
    own = f"{KEYS.robot_goal('tb3_1')}/@adv/pub/abcd/1/_"
    other = f"{KEYS.robot_goal('tb3_2')}/@adv/pub/abcd/1/_"
    for flow, message in (("ingress", "query"), ("egress", "reply"),
                          ("ingress", "declare_liveliness_subscriber"),
                          ("egress", "liveliness_token")):
        assert allowed(acl, "tb3_1", flow, message, own)
        assert not allowed(acl, "tb3_1", flow, message, other)
    # only the operator writes goals and e-stops
    for user in ("tb3_1", "tb3_1-ros2", "sim", "mocap"):
        assert not allowed(acl, user, "ingress", "put", KEYS.robot_goal("tb3_1")), user
        assert not allowed(acl, user, "ingress", "put", KEYS.robot_estop("tb3_1")), user
    assert allowed(acl, "operator", "ingress", "put", KEYS.robot_goal("tb3_2"))
    assert allowed(acl, "operator", "ingress", "put", KEYS.estop())
    assert not allowed(acl, "operator", "ingress", "put", KEYS.robot_cmd_vel("tb3_1"))


def test_edge_roles_get_what_they_need_and_no_more():
    acl = _acl(["tb3_1", "tb3_2"])
    bridge = "tb3_1-ros2"
    assert allowed(acl, bridge, "ingress", "put", KEYS.robot_scan("tb3_1"))
    assert not allowed(acl, bridge, "ingress", "put", KEYS.robot_scan("tb3_2"))
    assert allowed(acl, bridge, "egress", "put", KEYS.robot_cmd_vel("tb3_1"))
    assert not allowed(acl, bridge, "egress", "put", KEYS.robot_cmd_vel("tb3_2"))
    assert allowed(acl, bridge, "egress", "put", KEYS.robot_estop("tb3_1"))
    assert not allowed(acl, bridge, "ingress", "put", KEYS.robot_pose("tb3_1"))
    assert allowed(acl, "mocap", "ingress", "put", KEYS.robot_pose("tb3_2"))
    assert not allowed(acl, "mocap", "ingress", "put", KEYS.robot_scan("tb3_2"))
    assert not allowed(acl, "mocap", "ingress", "put", KEYS.robot_cmd_vel("tb3_2"))
    assert allowed(acl, "sim", "ingress", "put", KEYS.robot_scan("tb3_2"))
    assert allowed(acl, "sim", "ingress", "declare_subscriber", KEYS.robot_cmd_vel("*"))
    assert not allowed(acl, "sim", "ingress", "put", KEYS.robot_pose("tb3_2"))
    assert not allowed(acl, "sim", "ingress", "put", KEYS.robot_goal("tb3_2"))


def test_subjects_need_name_and_certificate_of_one_identity():
    acl = _acl(["tb3_1"])
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    for subject in acl["subjects"]:
        assert subject["usernames"] == subject["cert_common_names"] == [subject["id"]]


@pytest.mark.parametrize("robots", [[], ["bad id"], ["a/b"], ["x", "x"]])
def test_bad_robot_lists_are_refused(robots):
    with pytest.raises(LabConfigError):
        _acl(robots)


def _load(path: Path) -> dict:
    return json.loads("\n".join(line for line in path.read_text().splitlines()
                                if not line.startswith("//")))


def test_written_lab_files_certificates_and_permissions(tmp_path: Path):
    layout = LabLayout(listen="tls/0.0.0.0:7447", router_host="192.0.2.10")
    written = write_lab(tmp_path, KEYS, ["tb3_1", "tb3_2"], layout)
    assert set(written) == {"tb3_1", "tb3_1-ros2", "tb3_2", "tb3_2-ros2", "sim", "mocap",
                            "operator"}
    users = dict(line.split(":", 1) for line in (tmp_path / "users.txt").read_text().split())
    assert set(users) == set(written) and len(set(users.values())) == len(users)
    for private in [tmp_path / "users.txt", tmp_path / "router.key",
                    *(p.parent / "key.pem" for p in written.values()), *written.values()]:
        assert stat.S_IMODE(private.stat().st_mode) == 0o600, private
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    server = x509.load_pem_x509_certificate((tmp_path / "router.pem").read_bytes())
    server.verify_directly_issued_by(ca)
    sans = server.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "192.0.2.10" in {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)}
    for user, path in written.items():
        cert = x509.load_pem_x509_certificate((path.parent / "cert.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == user
        assert isinstance(cert.public_key(), ec.EllipticCurvePublicKey)
        body = _load(path)
        assert body["mode"] == "client"
        assert body["connect"]["endpoints"] == ["tls/192.0.2.10:7447"]
        assert body["transport"]["auth"]["usrpwd"] == {"user": user, "password": users[user]}
        assert body["scouting"]["multicast"]["enabled"] is False
        zenoh.Config.from_file(str(path))  # zenoh accepts it
    router = _load(tmp_path / "router.json5")
    assert router["transport"]["link"]["tls"]["enable_mtls"] is True
    assert router["transport"]["link"]["protocols"] == ["tls"]
    zenoh.Config.from_file(str(tmp_path / "router.json5"))


def test_cli_exit_codes(tmp_path: Path, capsys):
    assert cli_main(["lab-config", "--robots", "tb3_1", "--out", str(tmp_path / "ok")]) == 0
    assert (tmp_path / "ok" / "clients" / "tb3_1" / "client.json5").exists()
    assert cli_main(["lab-config", "--robots", "no good", "--out", str(tmp_path / "x")]) == 2
    assert cli_main(["lab-config", "--robots", "a", "--port", "0",
                     "--out", str(tmp_path / "y")]) == 2
    assert "insetnav lab-config" in capsys.readouterr().err


def test_the_shipped_example_router_config_matches_the_generator():
    example = _load(REPO / "deploy/router/lab.json5")
    robots = sorted({s["id"] for s in example["access_control"]["subjects"]}
                    & {f"tb3_{i}" for i in range(1, 33)})
    assert robots, "the example has robots"
    assert example["access_control"] == access_control(lab_principals(KeySpace(), robots),
                                                       "insetnav")
    zenoh.Config.from_file(str(REPO / "deploy/router/lab.json5"))
