"""Generate test/data/rosdep_keys_jazzy_noble.tsv: every rosdep key that resolves for ROS 2 Jazzy
on Ubuntu Noble, from a clone of https://github.com/ros/rosdistro.

    python test/data/make_rosdep_keys.py /path/to/rosdistro [--commit SHA] > test/data/rosdep_keys_jazzy_noble.tsv

Read from the clone's git HEAD (or ``--commit``), not its work tree: ``rosdep/base.yaml`` and
``rosdep/python.yaml`` (system and pip keys) and ``jazzy/distribution.yaml`` (the released ROS
packages, each a key that rosdep resolves to ``ros-jazzy-<name>``).  A system key resolves on
Noble as rosdep resolves it: its ``ubuntu`` entry is a package list, or a mapping whose
``noble`` (else ``'*'``) entry is a list or an installer mapping, or an installer mapping
itself (``apt``/``pip``/``source`` with ``packages``); ``null`` or an empty list means "not
available" and the key is left out.  Output: ``#`` header lines (source, commit, date), then
``key<TAB>installer<TAB>packages`` (space-separated; installer ``apt``, ``pip`` or ``ros``).
"""
from __future__ import annotations

import argparse
import datetime
import subprocess
import sys

import yaml

CODENAME = "noble"
OS = "ubuntu"
DISTRO = "jazzy"
INSTALLERS = ("apt", "pip", "source")


def git_show(repo: str, commit: str, path: str) -> str:
    return subprocess.run(["git", f"--git-dir={repo}", "show", f"{commit}:{path}"], check=True,
                          capture_output=True, text=True).stdout


def installer_packages(rule) -> tuple[str, list[str]] | None:
    """(installer, packages) of one resolved rule, or None when it is unavailable."""
    if rule is None:
        return None
    if isinstance(rule, list):
        return ("apt", [str(p) for p in rule]) if rule else None
    if isinstance(rule, dict):
        for installer in INSTALLERS:
            if installer in rule:
                spec = rule[installer]
                if spec is None:
                    return None
                packages = spec.get("packages", []) if isinstance(spec, dict) else spec
                if installer == "source":
                    return ("source", [])
                return (installer, [str(p) for p in packages or []]) if packages else None
        if "packages" in rule:  # {packages: [...]} directly: the default installer (apt)
            return ("apt", [str(p) for p in rule["packages"]]) if rule["packages"] else None
    return None


def resolve(definition) -> tuple[str, list[str]] | None:
    """How rosdep resolves one key's definition on Ubuntu Noble, or None."""
    if not isinstance(definition, dict) or OS not in definition:
        return None
    rule = definition[OS]
    if isinstance(rule, dict) and not any(i in rule for i in INSTALLERS) and "packages" not in rule:
        if CODENAME in rule:
            rule = rule[CODENAME]
        elif "*" in rule:
            rule = rule["*"]
        else:
            return None
    return installer_packages(rule)


def ros_packages(distribution: dict) -> list[str]:
    """Every released package of the distribution file (REP 143: a release without a package
    list is one package named after the repository)."""
    out = []
    for name, repo in (distribution.get("repositories") or {}).items():
        release = (repo or {}).get("release")
        if not release or not release.get("version"):
            continue
        out.extend(release.get("packages") or [name])
    return sorted(set(out))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("repo", help="the rosdistro git directory (a bare clone or its .git)")
    ap.add_argument("--commit", default="HEAD")
    ap.add_argument("--date", default=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"),
                    help="the date the files were taken (UTC)")
    args = ap.parse_args()
    sha = subprocess.run(["git", f"--git-dir={args.repo}", "rev-parse", args.commit], check=True,
                         capture_output=True, text=True).stdout.strip()
    committed = subprocess.run(["git", f"--git-dir={args.repo}", "log", "-1", "--format=%cI", sha], check=True,
                               capture_output=True, text=True).stdout.strip()
    rows: dict[str, tuple[str, list[str]]] = {}
    for path in ("rosdep/base.yaml", "rosdep/python.yaml"):
        for key, definition in (yaml.safe_load(git_show(args.repo, sha, path)) or {}).items():
            resolved = resolve(definition)
            if resolved is not None:
                rows[str(key)] = resolved
    for package in ros_packages(yaml.safe_load(git_show(args.repo, sha, f"{DISTRO}/distribution.yaml"))):
        rows[package] = ("ros", [f"ros-{DISTRO}-{package.replace('_', '-')}"])
    out = sys.stdout
    out.write(f"# rosdep keys that resolve for ROS 2 {DISTRO} on {OS} {CODENAME}\n")
    out.write("# source: https://github.com/ros/rosdistro rosdep/base.yaml, rosdep/python.yaml, "
              f"{DISTRO}/distribution.yaml\n")
    out.write(f"# commit: {sha} (committed {committed})\n")
    out.write(f"# taken: {args.date}\n")
    out.write("# generated by test/data/make_rosdep_keys.py; columns: key, installer, packages\n")
    for key in sorted(rows):
        installer, packages = rows[key]
        out.write(f"{key}\t{installer}\t{' '.join(packages)}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
