#!/usr/bin/env bash
# Run the test suite while tcpdump watches a non-loopback interface for DDS (RTPS) packets.
# Usage: bash scripts/check-loopback-only.sh [IFACE]   (default: the interface of the default route)
# Prints the number of RTPS packets and of all UDP packets seen there; exits 1 if any RTPS.
set -euo pipefail
cd "$(dirname "$0")/.."
IFACE=${1:-$(ip route show default 2>/dev/null | awk '{print $5; exit}')}
[ -n "$IFACE" ] || { echo "no default-route interface; name one" >&2; exit 2; }
command -v tcpdump >/dev/null || { echo "tcpdump is not installed (apt-get install tcpdump)" >&2; exit 2; }
PCAP=$(mktemp --suffix=.pcap)
tcpdump -i "$IFACE" -n -U -w "$PCAP" udp 2>/dev/null &
TD=$!
trap 'kill $TD 2>/dev/null || true; rm -f "$PCAP"' EXIT
sleep 1
bash scripts/run-tests.sh "$@" | tail -n 1
sleep 1
kill -INT $TD; wait $TD 2>/dev/null || true
RTPS=$(tcpdump -n -r "$PCAP" 'udp[8:4] = 0x52545053' 2>/dev/null | wc -l)
UDP=$(tcpdump -n -r "$PCAP" 2>/dev/null | wc -l)
echo "interface $IFACE: $RTPS RTPS (DDS) packets, $UDP UDP packets in all"
[ "$RTPS" -eq 0 ]
