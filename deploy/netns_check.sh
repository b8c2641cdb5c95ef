#!/usr/bin/env bash
# Multi-host check: the lab router, the sim + mocap host and every agent in their own
# network namespace, joined by private veth links to a bridge in the router's namespace
# (10.77.0.0/24, addresses that exist only inside these namespaces). The agents reach the
# router over TLS with their lab-config credentials, behind its ACL; a lockstep scenario
# runs across the namespaces and must succeed.
#
#   sudo deploy/netns_check.sh [OUT_DIR]      exit 0 pass, 1 fail, 77 skipped (with reason)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
out="${1:-$(mktemp -d /tmp/insetnav-netns.XXXXXX)}"
tag="insetnav$$"
robots=(r1 r2)
hosts=(rt sim "${robots[@]}")
pids=()

skip() { echo "SKIP: $*"; exit 77; }

probe="${tag}probe"
if ! command -v ip >/dev/null; then skip "the ip command (iproute2) is not installed"; fi
if ! err=$(ip netns add "$probe" 2>&1); then skip "ip netns is not permitted here: $err"; fi
ip netns del "$probe"

cleanup() {
    for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$pid" 2>/dev/null || true
    done
    for h in "${hosts[@]}"; do ip netns del "$tag-$h" 2>/dev/null || true; done
}
trap cleanup EXIT

in_ns() { local h=$1; shift; ip netns exec "$tag-$h" "$@"; }

for h in "${hosts[@]}"; do
    ip netns add "$tag-$h"
    in_ns "$h" ip link set lo up
done
in_ns rt ip link add br0 type bridge
in_ns rt ip addr add 10.77.0.1/24 dev br0
in_ns rt ip link set br0 up
i=1
for h in sim "${robots[@]}"; do
    i=$((i + 1))
    ip link add "v${tag: -5}$i" type veth peer name "p${tag: -5}$i"
    ip link set "v${tag: -5}$i" netns "$tag-rt"
    ip link set "p${tag: -5}$i" netns "$tag-$h"
    in_ns rt ip link set "v${tag: -5}$i" master br0 up
    in_ns "$h" ip link set "p${tag: -5}$i" name eth0
    in_ns "$h" ip addr add "10.77.0.$i/24" dev eth0
    in_ns "$h" ip link set eth0 up
done

cd "$repo"
"$python" -m deploy.cli lab-config --robots "$(IFS=,; echo "${robots[*]}")" --out "$out/lab" \
    --namespace netns --router-host 10.77.0.1 --listen tls/10.77.0.1:7447 >/dev/null
cat > "$out/scenario.toml" <<'TOML'
name = "netns2"
seed = 5
duration_s = 30
lockstep = true
[world]
bounds = [-1.5, -1.5, 1.5, 1.5]
[[robots]]
id = "r1"
start = [-0.7, 0.0, 0.0]
goal = [0.7, 0.0]
[[robots]]
id = "r2"
start = [0.7, 0.08, 3.14159]
goal = [-0.7, 0.08]
TOML

start() {  # start HOST NAME ARGS...: a child in HOST's namespace, logged to OUT/NAME.log
    local h=$1 name=$2; shift 2
    # not through in_ns: a backgrounded function is a subshell, and $! would be that
    # subshell's pid, not the process's (cleanup would leave the python running)
    ip netns exec "$tag-$h" "$python" -m deploy.cli "$@" >"$out/$name.log" 2>&1 &
    pids+=($!)
}
cfg() { echo "$out/lab/clients/$1/client.json5"; }

start rt router router --config "$out/lab/router.json5"
for _ in $(seq 100); do
    in_ns sim "$python" -c "import socket,sys; s=socket.socket(); s.settimeout(0.2); \
sys.exit(s.connect_ex(('10.77.0.1', 7447)))" && break
    sleep 0.1
done
start sim mocap mocap --source sim --namespace netns --zenoh-config "$(cfg mocap)"
goals=("0.7 0.0" "-0.7 0.08")
for k in "${!robots[@]}"; do
    r=${robots[$k]}
    # shellcheck disable=SC2086  # the goal is two numbers
    start "$r" "agent_$r" agent --id "$r" --goal ${goals[$k]} --namespace netns \
        --zenoh-config "$(cfg "$r")"
done
in_ns sim "$python" -m deploy.cli sim "$out/scenario.toml" --lockstep --out "$out/run" \
    --namespace netns --zenoh-config "$(cfg sim)" >"$out/sim.log" 2>&1 || true

if "$python" - "$out/run/world_metrics.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
print(f"success={m['success']} n_collisions={m['n_collisions']}")
sys.exit(0 if m["success"] and m["n_collisions"] == 0 else 1)
PY
then
    echo "PASS: lockstep scenario across ${#hosts[@]} network namespaces (logs in $out)"
else
    echo "FAIL: see $out/*.log"
    exit 1
fi
