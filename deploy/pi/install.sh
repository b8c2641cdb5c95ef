#!/usr/bin/env bash
# Install insetnav on a Raspberry Pi (Raspberry Pi OS bookworm, Python 3.11) into a venv,
# with the systemd units for one robot.
#
#   sudo deploy/pi/install.sh --robot tb3_1 --router-host mocap-pc.local \
#        --clients /path/to/lab/clients
#
# --robot ID        robot id (the systemd instance, keys NS/robot/ID/...)
# --router-host H   name or address of the lab router (must be in its certificate)
# --clients DIR     the clients/ folder written by `insetnav lab-config` (ID and ID-ros2
#                   are copied to /etc/insetnav/clients; nothing else is)
# --source PATH     what pip installs (default: this checkout)
# --prefix DIR      install root (default /opt/insetnav); --etc DIR (default /etc/insetnav)
# --no-systemd      do not install, enable or start units (staging, containers)
# --enable          enable and start the agent and bridge units after installing
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source_path="$(cd "$here/../.." && pwd)"
prefix=/opt/insetnav
etc=/etc/insetnav
robot=""
router_host=""
clients=""
systemd=1
enable=0

die() { echo "install.sh: $*" >&2; exit 2; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --robot) robot="${2:?}"; shift 2 ;;
        --router-host) router_host="${2:?}"; shift 2 ;;
        --clients) clients="${2:?}"; shift 2 ;;
        --source) source_path="${2:?}"; shift 2 ;;
        --prefix) prefix="${2:?}"; shift 2 ;;
        --etc) etc="${2:?}"; shift 2 ;;
        --no-systemd) systemd=0; shift ;;
        --enable) enable=1; shift ;;
        -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
        *) die "unknown option $1" ;;
    esac
done

[[ -n "$robot" ]] || die "--robot ID is required"
[[ "$robot" =~ ^[A-Za-z0-9_-]{1,64}$ ]] || die "invalid robot id '$robot'"
[[ -n "$router_host" ]] || die "--router-host is required"

if [[ -r /etc/os-release ]] && ! grep -q 'VERSION_CODENAME=bookworm' /etc/os-release; then
    echo "install.sh: warning: not Raspberry Pi OS / Debian bookworm; continuing" >&2
fi
python=python3.11
command -v "$python" >/dev/null || python=python3
"$python" - <<'PY' || die "Python >= 3.10 is needed"
import sys
sys.exit(0 if sys.version_info >= (3, 10) else 1)
PY
"$python" -m venv --help >/dev/null 2>&1 || die "python venv missing: apt-get install python3-venv"

if [[ $systemd -eq 1 ]] && ! id insetnav >/dev/null 2>&1; then
    useradd --system --no-create-home --shell /usr/sbin/nologin insetnav
fi

echo "== venv in $prefix/venv"
mkdir -p "$prefix"
"$python" -m venv "$prefix/venv"
"$prefix/venv/bin/pip" install --upgrade pip >/dev/null
# the agent and the bridge need numpy, pydantic, msgpack, zenoh and rosbags (all have
# aarch64 wheels for Python 3.11)
"$prefix/venv/bin/pip" install "$source_path"
# the ROS 2 bridge decodes CDR with rosbags
"$prefix/venv/bin/python" -c "import rosbags" 2>/dev/null || "$prefix/venv/bin/pip" install rosbags
"$prefix/venv/bin/insetnav" agent --help >/dev/null
"$prefix/venv/bin/insetnav" ros2-bridge --help >/dev/null

echo "== configuration in $etc"
install -d -m 0750 "$etc" "$etc/clients"
env_file="$etc/$robot.env"
if [[ -e "$env_file" ]]; then
    echo "keeping existing $env_file"
else
    sed -e "s/@ROBOT_ID@/$robot/g" -e "s/@ROUTER_HOST@/$router_host/g" \
        "$here/insetnav.env.template" > "$env_file"
    chmod 0640 "$env_file"
fi
if [[ -n "$clients" ]]; then
    for user in "$robot" "$robot-ros2"; do
        [[ -f "$clients/$user/client.json5" ]] || die "$clients/$user/client.json5 missing"
        install -d -m 0750 "$etc/clients/$user"
        install -m 0644 "$clients/$user/ca.pem" "$clients/$user/cert.pem" "$etc/clients/$user/"
        install -m 0640 "$clients/$user/key.pem" "$clients/$user/client.json5" \
            "$etc/clients/$user/"
    done
else
    echo "no --clients given: copy clients/$robot and clients/$robot-ros2 to $etc/clients"
fi

if [[ $systemd -eq 1 ]]; then
    chown -R root:insetnav "$etc"
    install -m 0644 "$here/insetnav-agent@.service" "$here/insetnav-ros2-bridge@.service" \
        /etc/systemd/system/
    systemctl daemon-reload
    if [[ $enable -eq 1 ]]; then
        systemctl enable --now "insetnav-ros2-bridge@$robot" "insetnav-agent@$robot"
    fi
    echo "== done: systemctl enable --now insetnav-ros2-bridge@$robot insetnav-agent@$robot"
else
    echo "== done (no systemd units installed)"
fi
