"""The player's rosbag2 services beside pause/resume/play_next/set_rate (issue 22 item 4):
``~/burst``, ``~/seek``, ``~/play``, ``~/get_rate`` (rcl_interfaces types) and ``~/stop``
(std_srvs/Empty). Each message is checked by its index, as in test_replay_control.py."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from std_srvs.srv import Empty
from test_replay_control import GAP_NS, T0, TOPIC, Listener, N, write_bag

from helpers import _reader, stop

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("services") / "play", GAP_NS)


@pytest.fixture(scope="module")
def listener() -> Any:
    lis = Listener()
    yield lis
    lis.close()


def values(**named: Any) -> SetParameters.Request:
    params = []
    for name, value in named.items():
        v = ParameterValue()
        if isinstance(value, int):
            v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
        else:
            v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
        params.append(Parameter(name=name, value=v))
    return SetParameters.Request(parameters=params)


def result(listener: Listener, name: str, **named: Any) -> tuple[bool, str]:
    answer = listener.call(SetParameters, name, values(**named)).results[0]
    return answer.successful, answer.reason


@pytest.mark.slow
def test_burst_seek_play_and_get_rate(bag: Path, listener: Listener, procs: Any) -> None:
    listener.got.clear()
    proc = procs.replay(str(bag), "-p", "--wait-for-subscribers", TOPIC, "-r", "2")
    err = _reader(proc)
    rate = listener.call(GetParameters, "get_rate", GetParameters.Request())
    assert rate.values[0].double_value == 2.0
    assert result(listener, "burst", num_messages=3) == (True, "actually_burst: 3")
    assert listener.wait_for(3) == [0, 1, 2]
    assert not result(listener, "burst", num_messages=-1)[0]
    assert result(listener, "seek", time=T0 + 10 * GAP_NS)[0]            # integer ns
    assert result(listener, "burst", num_messages=1) == (True, "actually_burst: 1")
    assert listener.wait_for(4) == [0, 1, 2, 10]
    assert result(listener, "seek", time=(T0 + 5 * GAP_NS) / 1e9)[0]     # double s, backwards
    assert result(listener, "burst", num_messages=1)[0]
    assert listener.wait_for(5) == [0, 1, 2, 10, 5]
    ok, _ = result(listener, "play", start_offset=15 * GAP_NS / 1e9, playback_duration=2 * GAP_NS / 1e9)
    assert ok                                                           # resumes: 15, 16, 17, then ends
    listener.spin_while(proc, timeout=20)
    assert listener.got == [0, 1, 2, 10, 5, 15, 16, 17]
    rc, _, _ = stop(proc, timeout=10)
    assert rc == 0, "".join(err)
    assert "published 8 messages" in "".join(err)


@pytest.mark.slow
def test_stop_ends_a_looping_replay_and_burst_needs_pause(bag: Path, listener: Listener, procs: Any) -> None:
    listener.got.clear()
    proc = procs.replay(str(bag), "-l", "-r", "4", "--wait-for-subscribers", TOPIC)
    err = _reader(proc)
    assert len(listener.wait_for(3)) >= 3
    assert result(listener, "burst", num_messages=2) == (False, "actually_burst: 0 (not paused)")
    listener.call(Empty, "stop")
    listener.spin_while(proc, timeout=20)
    rc, _, _ = stop(proc, timeout=10)
    assert rc == 0 and "Stopping play." in "".join(err), "".join(err)
    assert len(listener.got) < 10 * N    # a loop (one a second) would have gone on for 20 s
