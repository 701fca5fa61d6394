"""The value checks every node applies to its parameters at start-up and on each set (issue 23,
item 7), without a node: frame ids and topic names not blank, strings and arrays bounded."""
from __future__ import annotations

import array

import pytest

from microdubins_ros.nodes.parameters import MAX_ARRAY, MAX_STRING, check_value, must_not_be_empty


@pytest.mark.parametrize("name", ["frame_id", "map_frame_id", "goal_topic", "detections_topic", "field_topic"])
def test_frames_and_topics_must_not_be_blank(name):
    assert must_not_be_empty(name)
    for blank in ("", "  "):
        with pytest.raises(ValueError, match=f"^parameter {name}: must not be empty$"):
            check_value(name, blank)
    check_value(name, "map")


@pytest.mark.parametrize("name", ["active_robot", "regex", "output", "port"])
def test_other_strings_may_be_empty(name):
    assert not must_not_be_empty(name)
    check_value(name, "")


def test_strings_and_arrays_are_bounded():
    check_value("regex", "x" * MAX_STRING)
    with pytest.raises(ValueError, match=f"parameter regex: {MAX_STRING + 1} characters, at most {MAX_STRING}"):
        check_value("regex", "x" * (MAX_STRING + 1))
    check_value("robot_x", array.array("d", [0.0] * MAX_ARRAY))
    with pytest.raises(ValueError, match=f"parameter robot_x: {MAX_ARRAY + 1} entries, at most {MAX_ARRAY}"):
        check_value("robot_x", array.array("d", [0.0] * (MAX_ARRAY + 1)))
    with pytest.raises(ValueError, match="an entry of 5000 characters"):
        check_value("topics", ["/a", "b" * 5000])
    check_value("p", 3)
