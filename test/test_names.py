"""Stack namespaces without ROS: names, the launcher's params file, the recorder's selection,
the replay's remaps and the stack inputs (``core/names``; the running stacks: test_namespaces)."""
from __future__ import annotations

import pytest
import yaml

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.selection import TopicSelection
from microdubins_ros.commands.replay import namespaced
from microdubins_ros.core.names import check_namespace, resolve, ros_args, stack_namespace, strip
from microdubins_ros.core.stack_inputs import is_stack_input
from microdubins_ros.launch import ConfigError, load_config, namespaced_params, parse_config, write_params


@pytest.mark.parametrize("text, ns", [("", ""), ("/", ""), ("lab1", "/lab1"), ("/lab1/", "/lab1"),
                                      ("/a/b_2", "/a/b_2")])
def test_namespaces_are_normalised(text, ns):
    assert check_namespace(text) == ns


@pytest.mark.parametrize("text", ["/9lab", "/lab 1", "/a//b", "/lab-1", "~"])
def test_bad_namespaces_are_refused_in_one_line(text):
    with pytest.raises(ValueError, match="not a ROS namespace"):
        check_namespace(text)


def test_stack_names_resolve_into_the_namespace_and_back():
    assert ros_args("") == []
    assert ros_args("/lab1") == ["-r", "__ns:=/lab1", "-r", "/clock:=/lab1/clock",
                                 "-r", "/diagnostics:=/lab1/diagnostics"]
    assert resolve("/robots/poses", "") == "/robots/poses" and resolve("field", "") == "/field"
    assert resolve("/robots/poses", "/lab1") == resolve("robots/poses", "/lab1") == "/lab1/robots/poses"
    assert resolve("/lab1/field", "/lab1") == "/lab1/field"            # already inside
    assert resolve("/rosout", "/lab1") == "/rosout" and resolve("~/status", "/lab1") == "~/status"
    assert resolve("planner", "/lab1") == "/lab1/planner"
    assert strip("/lab1/robots/poses", "/lab1") == "/robots/poses"
    assert strip("/lab2/robots/poses", "/lab1") is None and strip("/lab1x/field", "/lab1") is None
    assert strip("/field", "") == "/field"
    assert stack_namespace({"/robots/poses", "/field"}) == ""
    assert stack_namespace({"/lab1/robots/poses", "/lab1/field"}) == "/lab1"
    assert stack_namespace({"/lab1/robots/poses", "/lab2/robots/poses"}) == ""   # two rigs: none


def test_the_params_file_names_each_block_by_the_namespaced_node(tmp_path):
    config = load_config()
    assert config.namespace == ""
    params = namespaced_params(config.params, "/lab1")
    assert set(params) == {"/**"} | {f"/lab1/{k}" for k in config.params if k != "/**"}
    assert namespaced_params(config.params, "") is config.params
    with open(config.source) as f:
        data = yaml.safe_load(f)
    data["launch"]["namespace"] = "lab2"
    named = parse_config(data, config.source)
    assert named.namespace == "/lab2"
    written = yaml.safe_load(write_params(named, tmp_path).read_text())
    assert written["/lab2/simulator"] == config.params["simulator"]
    data["launch"]["namespace"] = "/2x"
    with pytest.raises(ConfigError, match="launch.namespace"):
        parse_config(data, config.source)


def test_a_namespaced_selection_takes_its_namespace_by_the_names_at_the_root():
    sel = TopicSelection(topics=["/robots/poses"], regex=r"^/[^/]+/(goal|plan)$", namespace="/lab1")
    assert sel.wants("/lab1/robots/poses") and sel.wants("/lab1/robot1/goal")
    assert not sel.wants("/lab1/plan")     # the regex sees /plan (the full name would match it)
    assert not sel.wants("/lab2/robots/poses") and not sel.wants("/robots/poses")
    assert not sel.wants("/lab2/robot1/goal") and not sel.wants("/lab1/robot1/pose")
    everything = TopicSelection(all=True, namespace="/lab1")
    assert everything.wants("/lab1/clock") and not everything.wants("/clock")
    assert not everything.wants("/rosout")
    root = TopicSelection(all=True)
    assert root.wants("/lab1/clock") and root.wants("/clock")      # no namespace: every topic
    with pytest.raises(BagError):
        TopicSelection(all=True, namespace="/9")


def test_a_replay_into_a_namespace_publishes_every_topic_there():
    topics = ["/robots/poses", "/clock", "/rosout", "chatter"]
    assert namespaced(topics, {}, "", "") == {}
    assert namespaced(topics, {"/chatter": "/talk"}, "/lab3", "") == {
        "/robots/poses": "/lab3/robots/poses", "/clock": "/lab3/clock", "/rosout": "/rosout",
        "/chatter": "/lab3/talk"}
    assert namespaced(["/lab1/robots/poses"], {}, "/lab3", "/lab1") == {"/lab1/robots/poses": "/lab3/robots/poses"}


def test_the_stack_inputs_of_a_namespace():
    assert is_stack_input("/field") and not is_stack_input("/lab1/field")
    assert is_stack_input("/lab1/field", "/lab1") and is_stack_input("/lab1/robot1/goal", "/lab1")
    assert is_stack_input("/lab1/reset/_service_event", "/lab1")
    assert not is_stack_input("/lab2/field", "/lab1") and not is_stack_input("/field", "/lab1")
