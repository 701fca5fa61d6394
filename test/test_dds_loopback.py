"""DDS binds loopback only when discovery is local, and DDS security is refused in one line
where Fast DDS lacks it (``core.transport``, issue 23 item 10).

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` alone, rmw_fastrtps binds UDP sockets on
0.0.0.0 and on the external interface's address; the launcher and the CLI tools switch to the
bundled Fast DDS profile, so every UDP socket of every node binds 127.0.0.1.  The sockets are
read from ``/proc/PID/fd`` (socket inodes) and ``/proc/PID/net/udp{,6}``.
"""
from __future__ import annotations

import ipaddress
import os
import socket
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from helpers import Stack, microdubins, stack_config, wait_ready, wait_until
from microdubins_ros.core import transport
from microdubins_ros.launch import launch_env


def udp_bound(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every UDP socket process ``pid`` holds."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    bound = []
    for name, family in (("udp", socket.AF_INET), ("udp6", socket.AF_INET6)):
        try:
            lines = Path(f"/proc/{pid}/net/{name}").read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            address, port = fields[1].split(":")
            raw = bytes.fromhex(address)   # 32-bit words in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            bound.append((socket.inet_ntop(family, raw), int(port, 16)))
    return bound


def not_loopback(bound: list[tuple[str, int]]) -> list[tuple[str, int]]:
    return [(a, p) for a, p in bound if not ipaddress.ip_address(a).is_loopback]


def has_external_interface() -> bool:
    """True if this host has an IPv4 address besides loopback (what the default transport binds)."""
    with open("/proc/net/route") as f:
        return any(line.split()[1] == "00000000" for line in f.readlines()[1:])


# ---- which environment gets the profile (no ROS) ----------------------------------------------

def test_the_profile_applies_only_to_local_discovery_with_no_choice_of_ones_own() -> None:
    profile = transport.loopback_profile()
    assert profile is not None and profile.name == "fastdds_loopback.xml"
    local = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert transport.loopback_env(local) == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
                                             "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
    assert transport.loopback_env(local | {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})
    for other in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, {}, local | {"ROS_STATIC_PEERS": "10.0.0.2"},
                  local | {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                  local | {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                  local | {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}, local | {"ROS_LOCALHOST_ONLY": "1"},
                  local | {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        assert transport.loopback_env(other) == {}, other


@pytest.mark.parametrize("text", ["<profiles><participant", "<profiles><rtps><useBuiltinTransports>true"
                                  "</useBuiltinTransports></rtps></profiles>", "<profiles/>"])
def test_a_profile_that_is_not_the_loopback_one_leaves_the_range_alone(tmp_path: Path, text: str,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The range is swapped to SYSTEM_DEFAULT only for a readable profile with the builtin
    transports off: Fast DDS ignores a profile it cannot load, and SYSTEM_DEFAULT would then
    multicast on every interface."""
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / transport.PROFILE_NAME).write_text(text)
    monkeypatch.setattr(transport.resources, "files", lambda _package: tmp_path)
    assert transport.loopback_profile() is None
    assert transport.loopback_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) == {}


def test_the_launcher_sets_it_for_its_children() -> None:
    env = launch_env({"PATH": "/usr/bin"})        # range unset: the launcher's LOCALHOST default
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(transport.loopback_profile())
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in launch_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    mine = launch_env({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"})
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/mine.xml"
    assert mine["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_the_profile_allows_loopback_only() -> None:
    """The XML: no builtin transports; shared memory and UDPv4 on 127.0.0.1; 127.0.0.1 as the
    initial peer and the only metatraffic unicast locator (no multicast locator)."""
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(transport.loopback_profile()).getroot()
    participant = root.find("f:participant", ns)
    assert participant is not None and participant.get("is_default_profile") == "true"
    rtps = participant.find("f:rtps", ns)
    assert rtps.findtext("f:useBuiltinTransports", namespaces=ns) == "false"
    used = [t.text for t in rtps.findall("f:userTransports/f:transport_id", ns)]
    kinds = {d.findtext("f:transport_id", namespaces=ns): d for d in root.findall(".//f:transport_descriptor", ns)}
    assert sorted(kinds[t].findtext("f:type", namespaces=ns) for t in used) == ["SHM", "UDPv4"]
    udp = next(kinds[t] for t in used if kinds[t].findtext("f:type", namespaces=ns) == "UDPv4")
    assert [i.get("name") for i in udp.findall("f:interfaces/f:allowlist/f:interface", ns)] == ["127.0.0.1"]
    for where in ("f:builtin/f:metatrafficUnicastLocatorList", "f:builtin/f:initialPeersList"):
        assert [a.text for a in rtps.findall(f"{where}/f:locator/f:udpv4/f:address", ns)] == ["127.0.0.1"], where
    # no default unicast list: each transport announces its own locators (the UDP one 127.0.0.1 by
    # its allowlist), so user data between local processes goes over shared memory, in a segment
    # that holds a 2048x2048 frame (bench/bench_image_transport.py)
    assert rtps.find("f:defaultUnicastLocatorList", ns) is None
    shm = next(kinds[t] for t in used if kinds[t].findtext("f:type", namespaces=ns) == "SHM")
    assert int(shm.findtext("f:segment_size", namespaces=ns)) >= 2 * 2048 * 2048
    assert rtps.find("f:builtin/f:metatrafficMulticastLocatorList", ns) is None


def test_the_socket_reader_sees_a_socket_of_this_process() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        assert ("127.0.0.1", s.getsockname()[1]) in udp_bound(os.getpid())


# ---- DDS security (SROS2) ----------------------------------------------------------------------

def test_the_wheels_fast_dds_has_no_security_and_says_so_in_one_line(tmp_path) -> None:
    """This venv's Fast DDS (the ros-fastrtps wheel) lacks the security plugins: the refusal
    names it.  A library with the PKI-DH plugin passes; security off, or another RMW, is not
    looked at."""
    import sys
    on = {"ROS_SECURITY_ENABLE": "true"}
    wheel = transport.fast_dds_library([sys.prefix])
    assert wheel is not None and not transport.has_security(wheel)
    line = transport.security_refusal(on)
    assert line is not None and str(wheel) in line and "\n" not in line
    secure = tmp_path / "lib" / "libfastrtps.so.2.14.5"
    secure.parent.mkdir()
    secure.write_bytes(b"\0" * 1000 + b"builtin.PKI-DH" + b"\0" * 10)
    assert transport.security_refusal(on, [str(tmp_path)]) is None
    assert transport.security_refusal(on, [str(tmp_path / "none")]) is None   # nothing found: rmw says
    assert transport.security_refusal({}) is None
    assert transport.security_refusal(on | {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) is None


@pytest.mark.ros
@pytest.mark.parametrize("argv", [("launch",), ("topics",)])
def test_security_on_is_refused_before_any_node_starts(argv: tuple[str, ...]) -> None:
    """ROS_SECURITY_ENABLE=true with the wheels: exit 2 and one line (it was a traceback from
    every node, each ending "This Fast DDS version doesn't have the security libraries")."""
    os.environ["ROS_SECURITY_ENABLE"] = "true"
    try:
        r = microdubins(*argv, timeout=60)
    finally:
        del os.environ["ROS_SECURITY_ENABLE"]
    assert r.returncode == 2, (r.stdout[-2000:], r.stderr[-2000:])
    assert r.stderr.count("\n") == 1 and "built without DDS security" in r.stderr, r.stderr
    assert "Traceback" not in r.stdout + r.stderr


# ---- a running stack --------------------------------------------------------------------------

@pytest.mark.ros
@pytest.mark.slow
def test_every_node_binds_loopback_only_and_the_stack_works(tmp_path) -> None:
    """A launched stack (range LOCALHOST, as the test run sets): every UDP socket of every node
    binds 127.0.0.1, and a goal still arrives.  This test process's own client, made with
    LOCALHOST and no profile, is the control: its sockets bind 0.0.0.0 (and the external address)."""
    from microdubins_ros.nodes.client import StackClient
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ
    with Stack(stack_config(), tmp_path) as stack:
        wait_ready(stack, 60)
        with StackClient("loopback_test") as client:
            assert client.wait_ready(60), stack.log()
            verdict = client.verdict(client.send_goal(2.0, 2.0), 60)
            assert verdict is not None and verdict["state"] == "arrived", (verdict, stack.log()[-3000:])
            nodes = stack.children()
            assert len(nodes) >= 2, stack.log()
            sockets = {pid: udp_bound(pid) for pid in nodes}
            assert all(sockets.values()), sockets            # each node holds DDS sockets
            outside = {pid: not_loopback(b) for pid, b in sockets.items() if not_loopback(b)}
            assert outside == {}, f"nodes bound beyond loopback: {outside}"
            if has_external_interface():
                mine = wait_until(lambda: not_loopback(udp_bound(os.getpid())), 10)
                assert mine, "the unprofiled control bound loopback only: the check would not see a leak"
