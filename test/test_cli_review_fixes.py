"""Review of issue 10's CLI: replay ``-s mcap``, the --help table of what differs from ros2 (true
and complete against Jazzy's flags), SIGINT when the shell started a command with SIGINT
ignored (``cmd &`` in a script), ``param``'s help, record's bad regex, a closed stdout
(``| head``), and ``bag info``'s layout."""
from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import time
from pathlib import Path

import pytest

from helpers import PYTHON, ROOT, ros_env
from microdubins_ros.bag.info import format_time, info_text
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.cli import ROS2_DIFFERENCES, build_parser, differences_table, main

#: Jazzy's flags (ros2bag/verb/record.py, play.py, info.py and ros2bag/api; ros2topic/verb/
#: list.py, echo.py and ros2topic/api; ros2param/verb/*.py; ros2cli/node/strategy.py, direct.py).
_STRATEGY = ["--no-daemon", "--spin-time", "-s", "--use-sim-time"]
_QOS = ["--qos-profile", "--qos-depth", "--qos-history", "--qos-reliability", "--qos-durability",
        "--qos-liveliness", "--qos-liveliness-lease-duration-seconds"]
JAZZY = {
    "record": ["-a", "--all", "--all-topics", "--all-services", "-e", "--regex", "--exclude-regex",
               "--exclude-topic-types", "--exclude-topics", "--exclude-services",
               "--include-hidden-topics", "--include-unpublished-topics", "--topics",
               "--topic-types", "--services", "-o", "--output", "-s", "--storage", "-f",
               "--serialization-format", "--no-discovery", "-p", "--polling-interval",
               "--ignore-leaf-topics", "--qos-profile-overrides-path", "-b", "--max-bag-size",
               "-d", "--max-bag-duration", "--max-cache-size", "--storage-preset-profile",
               "--storage-config-file", "--start-paused", "--use-sim-time", "--node-name",
               "--custom-data", "--snapshot-mode", "--compression-queue-size",
               "--compression-threads", "--compression-threads-priority", "--compression-mode",
               "--compression-format", "--disable-keyboard-controls", "--log-level"],
    "replay": ["-s", "--storage", "--read-ahead-queue-size", "-r", "--rate", "--topics",
               "--services", "-e", "--regex", "-x", "--exclude-regex", "--exclude-topics",
               "--exclude-services", "--qos-profile-overrides-path", "-l", "--loop", "--remap",
               "-m", "--storage-config-file", "--clock", "--clock-topics", "--clock-topics-all",
               "-d", "--delay", "--playback-duration", "--playback-until-sec",
               "--playback-until-nsec", "--disable-keyboard-controls", "-p", "--start-paused",
               "--start-offset", "--wait-for-all-acked", "--disable-loan-message",
               "--publish-service-requests", "--service-requests-source", "--log-level"],
    "bag info": ["-s", "--storage", "-t", "--topic-name", "-v", "--verbose"],
    "topics": ["-t", "--show-types", "-c", "--count-topics", "--include-hidden-topics", "-v",
               "--verbose", *_STRATEGY],
    "echo": ["--csv", "--field", "--filter", "--flow-style", "-f", "--full-length", "-i",
             "--include-message-info", "--no-arr", "--no-lost-messages", "--no-str", "--once",
             "--raw", "--timeout", "-l", "--truncate-length", *_QOS, *_STRATEGY],
    "param": ["--filter", "--include-hidden-nodes", "--param-prefixes", "--param-type",
              "--hide-type", "--timeout", *_STRATEGY],
}
FLAG = re.compile(r"(?<![\w-])(-{1,2}[a-z][a-z-]*)(\[-[a-z-]+\])?")


def _cdr_string(text: str) -> bytes:
    data = text.encode() + b"\0"
    return b"\0\1\0\0" + struct.pack("<I", len(data)) + data


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """400 std_msgs/String messages over 20 s on /review_a."""
    folder = tmp_path_factory.mktemp("review") / "bag"
    with BagWriter(folder) as writer:
        topic = writer.add_topic("/review_a", "std_msgs/msg/String")
        for i in range(400):
            writer.write(topic, _cdr_string(f"m{i}"), 1_700_000_000_000_000_000 + i * 50_000_000,
                         1_700_000_000_000_000_000 + i)
    return folder


def run(capsys, *argv: str) -> tuple[int, str, str]:
    """``microdubins ARGV`` in this process: status, stdout, stderr."""
    capsys.readouterr()
    try:
        status = main(list(argv))
    except SystemExit as exc:
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


# ---- 1: replay -s/--storage -----------------------------------------------------------------

@pytest.mark.ros
def test_replay_accepts_storage_mcap_only(bag: Path, capsys) -> None:
    for flag in ("-s", "--storage"):
        assert build_parser().parse_args(["replay", flag, "mcap", str(bag)]).storage == "mcap"
    status, out, err = run(capsys, "replay", "-s", "sqlite3", str(bag))
    assert status == 2 and not out and err.count("\n") == 1 and "invalid choice" in err, err


# ---- 2: the --help table --------------------------------------------------------------------

def _subparser(command: str):
    parser = build_parser()
    for word in command.split():
        parser = next(a for a in parser._actions if a.dest in ("command", "bag_command")).choices[word]
    return parser


def _table_flags(command: str) -> set[str]:
    """Flags the table names in the rows of ``command`` ([-x] spelled out, a/b split)."""
    flags = set()
    for cmd, text in ROS2_DIFFERENCES:
        if cmd != command and not (command == "topics" and "topics refuse" in text):
            continue
        for flag, tail in FLAG.findall(text):
            flags.add(flag)
            if tail:
                flags.add(flag + tail[1:-1])
    return flags


def _refused(capsys, command: str, flag: str, bag: Path) -> bool:
    head = {"record": ["record", "-a"], "replay": ["replay", str(bag)],
            "bag info": ["bag", "info", str(bag)], "topics": ["topics"],
            "echo": ["echo", "/t"], "param": ["param", "list", "planner"]}[command]
    status, _, err = run(capsys, *head, flag)
    return status == 2 and err.count("\n") == 1 and f"unrecognized arguments: {flag}" in err


@pytest.mark.ros
@pytest.mark.parametrize("command", sorted(JAZZY))
def test_every_jazzy_flag_is_accepted_or_in_the_table_and_refused(command: str, bag: Path,
                                                                    capsys) -> None:
    known = set(_subparser(command)._option_string_actions)
    named = _table_flags(command)
    missing = [f for f in JAZZY[command] if f not in known and f not in named]
    assert not missing, f"{command}: neither accepted nor in the --help table: {missing}"
    for flag in sorted(f for f in JAZZY[command] if f not in known):
        assert _refused(capsys, command, flag, bag), (command, flag)


@pytest.mark.ros
def test_table_rows_are_true(capsys) -> None:
    status, out, _ = run(capsys, "--help")
    assert status == 0 and differences_table() in out
    rows = out[out.index("differs from ros2:"):].splitlines()
    assert all(len(line) <= 100 for line in rows), max(rows, key=len)
    text = " ".join(d for _, d in ROS2_DIFFERENCES)
    for words in ("~/toggle_paused extra", "~/split_bagfile and ~/snapshot are std_srvs Trigger", "(read-only)",
                  "--timeout S default 5 (ros2: 1)", "wrong type exits 2 before",
                  "stdin and stdout are a terminal", "--clock drops the bag's own /clock"):
        assert words in text, words
    # what the rows claim about flags that do exist
    assert _subparser("param")._option_string_actions["--timeout"].default == 5.0
    assert _subparser("replay")._option_string_actions["-s"].choices == ["mcap"]
    recording = (ROOT / "docs" / "recording.md").read_text()
    assert "split_bagfile" in recording and "`split_bag`" not in recording


# ---- 3: SIGINT with SIGINT ignored by the parent ----------------------------------------------

def _catches_sigint(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(re.search(r"^SigCgt:\s*([0-9a-f]+)", status, re.M).group(1), 16)
    return bool(caught >> (signal.SIGINT - 1) & 1)


@pytest.mark.ros
@pytest.mark.parametrize("command", ["replay", "echo", "record"])
def test_sigint_stops_a_command_started_with_sigint_ignored(command: str, bag: Path,
                                                             tmp_path: Path) -> None:
    argv = {"replay": ["replay", "-s", "mcap", str(bag)],
            "echo": ["echo", "/review_nothing", "std_msgs/msg/String"],
            "record": ["record", "--topics", "/review_nothing", "-o", str(tmp_path / "rec")]}[command]
    with open(tmp_path / "out", "w") as out, open(tmp_path / "err", "w") as err:
        proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", *argv], env=ros_env(),
                                cwd=str(ROOT), stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 20
        while not _catches_sigint(proc.pid) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(3.0)                     # into its main loop (replay: 20 s of bag to play)
        assert proc.poll() is None, (tmp_path / "err").read_text()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    stderr = (tmp_path / "err").read_text()
    assert rc in (0, 130) and "Traceback" not in stderr, (rc, stderr)


# ---- 4: param's help ------------------------------------------------------------------------

@pytest.mark.ros
def test_param_help_says_a_wrong_type_exits_2(capsys) -> None:
    _, out, _ = run(capsys, "param", "--help")
    text = " ".join(out.split())
    failed = text[text.index("Setting parameter failed"):text.index("Bad arguments")]
    assert "(exit 1)" in failed and "wrong type" not in failed, failed
    assert re.search(r"wrong type \(checked [^)]*before anything is sent\): one line, exit 2",
                     text), text


# ---- 5: record's bad regex ------------------------------------------------------------------

@pytest.mark.ros
@pytest.mark.parametrize("flags", [["-e", "("], ["-a", "-x", "["]])
def test_record_bad_regex_is_one_usage_line(flags: list[str], tmp_path: Path, capsys) -> None:
    status, out, err = run(capsys, "record", *flags, "-o", str(tmp_path / "rec"))
    assert status == 2 and not out and err.count("\n") == 1, err
    assert err.startswith("microdubins record: error: bad topic regex: "), err
    assert not (tmp_path / "rec").exists()


# ---- 6: a closed stdout ---------------------------------------------------------------------

@pytest.mark.parametrize("argv, unbuffered", [
    (["bag", "info", "BAG"], "1"), (["bag", "info", "BAG"], ""), (["bag", "info", "-v", "BAG"], "1"),
    (["plan", "--help"], "1"), (["--help"], ""),
])
def test_closed_stdout_is_quiet(argv: list[str], unbuffered: str, bag: Path) -> None:
    read, write = os.pipe()
    os.close(read)                                  # the reader is gone before the first write
    env = ros_env(PYTHONUNBUFFERED=unbuffered)
    try:
        proc = subprocess.run([PYTHON, "-m", "microdubins_ros.cli",
                               *[str(bag) if a == "BAG" else a for a in argv]],
                              env=env, cwd=str(ROOT), stdout=write, stderr=subprocess.PIPE,
                              text=True, timeout=60)
    finally:
        os.close(write)
    assert proc.returncode in (0, 141) and proc.stderr == "", (proc.returncode, proc.stderr)
    if argv[0] == "bag":
        assert proc.returncode == 141


# ---- 7: bag info layout ---------------------------------------------------------------------

def test_bag_info_layout_as_rosbag2(bag: Path) -> None:
    with BagReader(bag) as reader:
        lines = info_text(reader).splitlines()
    labels = [line.split(":")[0] for line in lines if not line.startswith(" ")]
    assert labels[:4] == ["Files", "Bag size", "Storage id", "Compression"], labels
    assert labels[labels.index("Messages") + 1] == "Topic information", labels


def test_dates_have_a_space_padded_day(monkeypatch) -> None:
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    try:
        assert format_time(1_699_315_200_123_456_789) == \
            "Nov  7 2023 00:00:00.123456789 (1699315200.123456789)"
        assert format_time(1_700_000_000_000_000_000).startswith("Nov 14 2023 22:13:20.")
    finally:
        monkeypatch.undo()
        time.tzset()
