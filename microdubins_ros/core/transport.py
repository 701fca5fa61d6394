"""DDS transports on loopback when discovery is local (ROS-free: environment variables only).

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, Jazzy's rmw_fastrtps (8.4) keeps discovery on
this host but adds a UDPv4 transport of its own that binds 0.0.0.0 and every interface's
address, whatever profile is loaded.  ``loopback_env`` therefore swaps the range for
``SYSTEM_DEFAULT`` (rmw then leaves the transports alone) and points Fast DDS at the bundled
profile ``config/fastdds_loopback.xml``, which does what LOCALHOST does for discovery (127.0.0.1
as the initial peer, no multicast) with shared memory and a UDPv4 transport allowed on
127.0.0.1 only.  Nodes on either setting discover each other.

``security_refusal`` turns ``ROS_SECURITY_ENABLE=true`` on a Fast DDS built without DDS security
(the PyPI wheels) into one line before any node starts, instead of a traceback from each.
"""
from __future__ import annotations

import mmap
import os
import sys
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from xml.etree import ElementTree

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PROFILE_FILE = "FASTRTPS_DEFAULT_PROFILES_FILE"     # the name Fast DDS 2.x reads
#: A setting of the user's own that the profile would override: then it is not applied.
OWN_CHOICES = (PROFILE_FILE, "FASTDDS_DEFAULT_PROFILES_FILE", "ROS_STATIC_PEERS",
               "FASTDDS_BUILTIN_TRANSPORTS", "ROS_LOCALHOST_ONLY")
FAST_DDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
PROFILE_NAME = "fastdds_loopback.xml"


def loopback_profile() -> Path | None:
    """The bundled Fast DDS profile (package data), or None if this copy lacks it or it is not
    the loopback profile (unreadable XML, builtin transports on): with the range swapped to
    SYSTEM_DEFAULT, a profile Fast DDS could not load would leave multicast on every interface."""
    path = Path(str(resources.files("microdubins_ros") / "config" / PROFILE_NAME))
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError):
        return None
    flags = [e.text for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "useBuiltinTransports"]
    return path if flags and all((f or "").strip() == "false" for f in flags) else None


def loopback_env(env: Mapping[str, str]) -> dict[str, str]:
    """The variables to change in ``env`` so that Fast DDS binds 127.0.0.1 only; empty unless
    the range is LOCALHOST, the RMW is Fast DDS and the user chose no profile, static peer,
    transport or ROS_LOCALHOST_ONLY of their own."""
    if env.get(RANGE) != "LOCALHOST" or env.get("RMW_IMPLEMENTATION", "") not in FAST_DDS_RMWS:
        return {}
    if any(env.get(name) for name in OWN_CHOICES):
        return {}
    profile = loopback_profile()
    if profile is None:
        return {}
    return {PROFILE_FILE: str(profile), RANGE: "SYSTEM_DEFAULT"}


#: The authentication plugin's name: in a Fast DDS built with security (-DSECURITY=ON) only.
SECURITY_MARK = b"builtin.PKI-DH"


def fast_dds_library(prefixes: Sequence[str]) -> Path | None:
    """The ``libfastrtps.so.X.Y.Z`` under the first of ``prefixes`` that has one, or None."""
    for prefix in prefixes:
        libs = [p for p in Path(prefix, "lib").glob("libfastrtps.so.*.*.*") if p.is_file()] if prefix else []
        if libs:
            return max(libs)
    return None


def has_security(library: Path) -> bool:
    """True if the Fast DDS ``library`` was built with the DDS security plugins."""
    with open(library, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        return data.find(SECURITY_MARK) >= 0


def security_refusal(env: Mapping[str, str], prefixes: Sequence[str] | None = None) -> str | None:
    """One line if ``env`` turns DDS security on (``ROS_SECURITY_ENABLE=true``) for a Fast DDS
    that lacks it, else None.  The library looked at is the wheels' (``sys.prefix/lib``), else
    a sourced ROS's (``AMENT_PREFIX_PATH``); when none is found rmw is left to say."""
    if env.get("ROS_SECURITY_ENABLE") != "true" or env.get("RMW_IMPLEMENTATION", "") not in FAST_DDS_RMWS:
        return None
    if prefixes is None:
        prefixes = [sys.prefix, *env.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    library = fast_dds_library(prefixes)
    if library is None or has_security(library):
        return None
    return (f"ROS_SECURITY_ENABLE=true, but this Fast DDS ({library}) was built without DDS security, "
            "as the PyPI wheels are: unset it, or see docs/dds-security.md")
