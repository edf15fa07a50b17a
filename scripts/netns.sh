#!/usr/bin/env bash
# Three "hosts" for the wpmec node graph on one Linux machine: one network namespace each for
# the simulator, the device scheduler and the policy, wired by veth pairs into one Linux bridge,
# on one /24 subnet with multicast (DDS discovery, 239.255.0.1) flooded between them.
#
#   scripts/netns.sh [--prefix P] [--subnet A.B.C] up       # create (idempotent; completes a partial one)
#   scripts/netns.sh [--prefix P] down                      # remove all of it (also after a failed up)
#   scripts/netns.sh [--prefix P] [--subnet A.B.C] status   # what exists, addresses, bytes per port
#   scripts/netns.sh [--prefix P] names                     # the namespace names, one per node
#
#   --prefix P       name prefix (default wpmec, or $WPMEC_NETNS_PREFIX); letters, digits, '-',
#                    at most 24 characters. Concurrent runs use different prefixes.
#   --subnet A.B.C   the /24 (default 10.231.0, or $WPMEC_NETNS_SUBNET); hosts get .1 .2 .3.
#
# What `up` makes, for prefix P (nothing is created in, or moved out of, the caller's namespace,
# so no interface of the machine is touched and its firewall never sees the traffic):
#
#   P-sim  eth0 A.B.C.1/24  ─┐
#   P-dev  eth0 A.B.C.2/24  ─┼─ veth ─ ports p-sim, p-dev, p-pol of bridge br0 in namespace P-br
#   P-pol  eth0 A.B.C.3/24  ─┘         (multicast snooping off: multicast is flooded to all ports)
#
# Each host namespace has lo up and routes for its /24 and for 224.0.0.0/4 via eth0. Because the
# bridge lives in its own namespace, runs with different prefixes never share a link even on the
# same subnet. Bytes that crossed the bridge: `status`, or `ip -n P-br -s -j link show` (the rx
# bytes of port p-sim are what the simulator sent, and so on).
#
# Run a node on a "host":  ip netns exec P-sim <command>   (as root). For ROS 2 across the hosts
# give every node ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the project's default, LOCALHOST, never
# leaves lo) and FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (Fast DDS >= 2.12; 2.14.5 here): /dev/shm is
# common to all namespaces of one kernel and Fast DDS's default transports open shared-memory
# segments there; 2.14 still sends over UDP only because the host id it hashes from the host name
# and the IPv4 addresses differs between the namespaces. UDPv4 alone does not depend on that.
# Example (what tests/integration/test_netns.py does through wpmec_bringup.graph.Graph;
# P.yaml: a params file such as runs/<name>/params.yaml of a `wpmec run`):
#
#   scripts/netns.sh --prefix demo up
#   export ROS_DOMAIN_ID=42 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET FASTDDS_BUILTIN_TRANSPORTS=UDPv4
#   ip netns exec demo-dev .venv/bin/python -m wpmec_scheduler.device_scheduler_node --ros-args --params-file P.yaml &
#   ip netns exec demo-pol .venv/bin/python -m wpmec_scheduler.policy_node --ros-args --params-file P.yaml &
#   ip netns exec demo-sim .venv/bin/python -m wpmec_sim.simulator_node --ros-args --params-file P.yaml
#   scripts/netns.sh --prefix demo down     # after the nodes have exited
#
# `down` deletes the four namespaces, and with them the veth pairs and the bridge; a namespace that
# still has a process in it loses its name at once and goes away when that process exits. One
# prefix is not meant for two concurrent callers. Needs root (CAP_SYS_ADMIN + CAP_NET_ADMIN) and
# iproute2; where they are missing (a CI container) `up` fails with the `ip` error.
# Exit codes: 0 ok; 1 failure, with the failing command and its message on stderr (status: something
# is missing or differs); 2 usage.
set -euo pipefail

PREFIX=${WPMEC_NETNS_PREFIX:-wpmec}
SUBNET=${WPMEC_NETNS_SUBNET:-10.231.0}
HOSTS=(sim dev pol)   # simulator, device_scheduler, policy

die() { echo "netns.sh: $*" >&2; exit 1; }
usage() { sed -n '\%^#   scripts/netns.sh%,\%^#   --subnet%p' "$0" | cut -c3- >&2; exit 2; }

CMD=""
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) [ $# -ge 2 ] || usage; PREFIX=$2; shift 2 ;;
    --prefix=*) PREFIX=${1#*=}; shift ;;
    --subnet) [ $# -ge 2 ] || usage; SUBNET=$2; shift 2 ;;
    --subnet=*) SUBNET=${1#*=}; shift ;;
    -h|--help) usage ;;
    up|down|status|names) [ -z "$CMD" ] || usage; CMD=$1; shift ;;
    *) echo "netns.sh: unknown argument '$1'" >&2; usage ;;
  esac
done
[ -n "$CMD" ] || usage
[[ $PREFIX =~ ^[A-Za-z0-9][A-Za-z0-9-]{0,23}$ ]] \
  || die "bad --prefix '$PREFIX': letters, digits and '-', at most 24 characters"
SUBNET=${SUBNET%.0/24}
[[ $SUBNET =~ ^([0-9]{1,3})\.([0-9]{1,3})\.([0-9]{1,3})$ ]] \
  && [ "${BASH_REMATCH[1]}" -le 255 ] && [ "${BASH_REMATCH[2]}" -le 255 ] && [ "${BASH_REMATCH[3]}" -le 255 ] \
  || die "bad --subnet '$SUBNET': three octets of a /24, e.g. 10.231.0"

BR_NS=$PREFIX-br
BR=br0

ns_exists() { [ -e "/run/netns/$1" ]; }

names() { for h in "${HOSTS[@]}"; do echo "$PREFIX-$h"; done; }

need_tools() {
  command -v ip >/dev/null 2>&1 || die "'ip' (iproute2) not found"
  [ "$(id -u)" -eq 0 ] || die "must run as root (network namespaces need CAP_SYS_ADMIN and CAP_NET_ADMIN)"
}

run() {  # run a command; on failure say which, with its message
  local out
  out=$("$@" 2>&1) || die "failed: $* : ${out:-exit status $?}"
}

up() {
  need_tools
  for ns in "$BR_NS" $(names); do
    ns_exists "$ns" || run ip netns add "$ns"
    run ip -n "$ns" link set lo up
  done
  if ! ip -n "$BR_NS" link show "$BR" >/dev/null 2>&1; then
    run ip -n "$BR_NS" link add "$BR" type bridge
  fi
  # flood multicast to every port (no IGMP querier here; no forwarding delay for a fresh port)
  run ip -n "$BR_NS" link set "$BR" type bridge mcast_snooping 0 stp_state 0 forward_delay 0
  run ip -n "$BR_NS" link set "$BR" up
  local i=0
  for h in "${HOSTS[@]}"; do
    i=$((i + 1))
    local ns=$PREFIX-$h port=p-$h
    # a veth pair made directly between the two namespaces: port $h on the bridge, eth0 on the host
    if ! ip -n "$BR_NS" link show "$port" >/dev/null 2>&1; then
      # a half-made pair cannot exist (veth ends die together), but a stray eth0 from an older up can
      ip -n "$ns" link del eth0 >/dev/null 2>&1 || true
      run ip -n "$BR_NS" link add "$port" type veth peer name eth0 netns "$ns"
    fi
    run ip -n "$BR_NS" link set "$port" master "$BR"
    run ip -n "$BR_NS" link set "$port" up
    run ip -n "$ns" link set eth0 multicast on
    local a
    for a in $(ip -n "$ns" -4 -o addr show dev eth0 scope global | awk '{print $4}'); do
      [ "$a" = "$SUBNET.$i/24" ] || run ip -n "$ns" addr del "$a" dev eth0   # an older --subnet
    done
    run ip -n "$ns" addr replace "$SUBNET.$i/24" dev eth0
    run ip -n "$ns" link set eth0 up
    run ip -n "$ns" route replace 224.0.0.0/4 dev eth0
  done
  echo "netns.sh: up: $(names | tr '\n' ' ')on $SUBNET.0/24 via bridge $BR in $BR_NS"
}

down() {
  need_tools
  local ns gone=""
  for ns in $(names) "$BR_NS"; do   # deleting a namespace deletes its veth ends and the bridge
    if ns_exists "$ns"; then
      run ip netns del "$ns"
      gone="$gone $ns"
    fi
  done
  echo "netns.sh: down: removed${gone:- nothing (none existed)}"
}

status() {  # exit 1 when anything `up` makes is missing or differs
  local ns bad=0 i=0 h
  for ns in "$BR_NS" $(names); do
    if ns_exists "$ns"; then echo "namespace $ns: present"; else echo "namespace $ns: missing"; bad=1; fi
  done
  for h in "${HOSTS[@]}"; do
    i=$((i + 1))
    if ns_exists "$PREFIX-$h"; then
      local addr
      addr=$(ip -n "$PREFIX-$h" -4 -o addr show dev eth0 scope global 2>/dev/null | awk '{print $4}' | tr '\n' ' ') || addr=""
      addr=${addr% }
      echo "  $PREFIX-$h eth0: ${addr:-no address} (expected $SUBNET.$i/24)"
      [ "$addr" = "$SUBNET.$i/24" ] || bad=1
    fi
  done
  if ns_exists "$BR_NS"; then
    for h in "${HOSTS[@]}"; do
      # /sys shows the namespace it was mounted in: read it from inside the bridge's namespace
      local d=/sys/class/net/p-$h/statistics rx tx
      if rx=$(ip netns exec "$BR_NS" cat "$d/rx_bytes" 2>/dev/null) \
          && tx=$(ip netns exec "$BR_NS" cat "$d/tx_bytes" 2>/dev/null); then
        echo "  port p-$h: rx_bytes $rx (sent by $PREFIX-$h) tx_bytes $tx (delivered to it)"
      else
        echo "  port p-$h: missing"; bad=1
      fi
    done
  fi
  return $bad
}

case "$CMD" in
  up) up ;;
  down) down ;;
  status) status ;;
  names) names ;;
esac
