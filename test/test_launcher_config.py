"""Launch configuration parsing, the bundled default and the params file (ROS-free)."""
import pytest
import yaml

from microdubins_ros.launch import ConfigError, bundled_config, load_config, parse_config, write_params


@pytest.mark.ros
def test_bundled_default_is_the_papers_example():
    cfg = load_config(None)
    assert bundled_config().is_file()
    names = [n.name for n in cfg.enabled]
    assert names == ["simulator", "planner", "visualizer"]
    rec = [n for n in cfg.nodes if n.name == "recorder"][0]
    assert rec.module == "microdubins_ros.nodes.recorder" and not rec.enabled
    sim = cfg.node_params("simulator")
    assert sim["robot_x"] == [0.0] and sim["robot_y"] == [0.0] and sim["robot_radius"] == [1.0]
    assert abs(sim["robot_yaw"][0] + 1.5707963267948966) < 1e-15
    assert cfg.node_params("planner")["p"] == 3 and cfg.node_params("planner")["use_sim_time"] is True
    assert cfg.extra["demo"]["goal"] == [4.0, 4.0]
    assert cfg.stop_timeout == 5.0


def test_params_file_holds_only_ros_blocks(tmp_path):
    cfg = load_config(None)
    data = yaml.safe_load(write_params(cfg, tmp_path).read_text())
    assert set(data) == {"/**", "simulator", "planner"}
    assert all(set(block) == {"ros__parameters"} for block in data.values())


@pytest.mark.ros
@pytest.mark.parametrize("doc, match", [
    ({}, "launch"),
    ({"launch": {"nodes": {}}}, "nodes"),
    ({"launch": {"nodes": {"sim": {}}}}, "module"),
    ({"launch": {"nodes": {"sim": {"module": "m", "respawn": "yes"}}}}, "respawn"),
    ({"launch": {"nodes": {"sim": {"module": "m", "colour": 1}}}}, "unknown"),
    ({"launch": {"nodes": {"sim": {"module": "m"}}, "stop_timeout": -1}}, "stop_timeout"),
    ({"launch": {"nodes": {"sim": {"module": "m"}}}, "sim": {"params": 1}}, "ros__parameters"),
])
def test_bad_configs_are_rejected_with_a_reason(doc, match):
    with pytest.raises(ConfigError, match=match):
        parse_config(doc)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("launch: [unclosed\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(bad)
