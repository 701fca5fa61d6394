#!/usr/bin/env bash
# Run the test suite while tcpdump watches a non-loopback interface for DDS (RTPS) packets, and
# `ss` samples the UDP sockets of the stack's processes (nodes started by the launcher and the
# `microdubins` tools) for any bound beyond 127.0.0.0/8 (core/transport.py, the Fast DDS
# loopback profile; test/test_dds_loopback.py checks the same for one stack).
# Usage: bash scripts/check-loopback-only.sh [IFACE [PYTEST ARGS...]]
#   IFACE: default the interface of the default route ("" for it); PYTEST ARGS go to run-tests.sh
# Prints the number of RTPS packets and of all UDP packets seen there, and the stack sockets
# bound beyond loopback; exits 1 if any RTPS packet or any such socket (or if a test failed).
set -euo pipefail
cd "$(dirname "$0")/.."
IFACE=${1:-$(ip route show default 2>/dev/null | awk '{print $5; exit}')}
[ $# -gt 0 ] && shift
[ -n "$IFACE" ] || { echo "no default-route interface; name one" >&2; exit 2; }
command -v tcpdump >/dev/null || { echo "tcpdump is not installed (apt-get install tcpdump)" >&2; exit 2; }
command -v ss >/dev/null || { echo "ss is not installed (apt-get install iproute2)" >&2; exit 2; }
PCAP=$(mktemp --suffix=.pcap)
SOCKS=$(mktemp)
tcpdump -i "$IFACE" -n -U -w "$PCAP" udp 2>/dev/null &
TD=$!
# every 2 s: "address:port pid" of each UDP socket held by a node or a microdubins tool of
# this run (its processes inherit MICRODUBINS_LOOPBACK_CHECK)
export MICRODUBINS_LOOPBACK_CHECK=$$
( set +e +o pipefail    # a process gone between ss and /proc is no error
  while sleep 2; do
    ss -uanpH 2>/dev/null | while read -r _ _ _ local _ users; do
      for pid in $(grep -o 'pid=[0-9]*' <<<"$users" | cut -d= -f2); do
        grep -qaE 'microdubins_ros\.(launch_child|cli)' "/proc/$pid/cmdline" 2>/dev/null \
          && tr '\0' '\n' <"/proc/$pid/environ" 2>/dev/null | grep -qx "MICRODUBINS_LOOPBACK_CHECK=$$" \
          && echo "$local $pid"
      done
    done
  done >>"$SOCKS" ) &
SAMPLER=$!
trap 'kill $TD $SAMPLER 2>/dev/null || true; rm -f "$PCAP" "$SOCKS"' EXIT
sleep 1
set +e
bash scripts/run-tests.sh "$@" | tail -n 1
SUITE=${PIPESTATUS[0]}
set -e
sleep 1
kill $SAMPLER 2>/dev/null || true
kill -INT $TD; wait $TD 2>/dev/null || true
RTPS=$(tcpdump -n -r "$PCAP" 'udp[8:4] = 0x52545053' 2>/dev/null | wc -l)
UDP=$(tcpdump -n -r "$PCAP" 2>/dev/null | wc -l)
SAMPLED=$(sort -u "$SOCKS" | wc -l)
OUTSIDE=$(sort -u "$SOCKS" | grep -vcE '^127\.' || true)
echo "interface $IFACE: $RTPS RTPS (DDS) packets, $UDP UDP packets in all"
echo "stack processes' UDP sockets: $SAMPLED seen, $OUTSIDE bound beyond 127.0.0.0/8"
sort -u "$SOCKS" | grep -vE '^127\.' | head -n 20 || true
[ "$SUITE" -eq 0 ] || echo "the test run itself exited with status $SUITE"
[ "$RTPS" -eq 0 ] && [ "$OUTSIDE" -eq 0 ] && [ "$SUITE" -eq 0 ]
