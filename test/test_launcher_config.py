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


def default_doc() -> dict:
    return yaml.safe_load(bundled_config().read_text())


@pytest.mark.parametrize("change, says", [
    (lambda d: d.update(planer={"ros__parameters": {"p": 3}}),
     "parameter block 'planer' names no node of launch.nodes (did you mean 'planner'?)"),
    (lambda d: d["planner"]["ros__parameters"].update(pp=3),
     "planner.ros__parameters.pp: node planner declares no parameter 'pp' (did you mean 'p'?)"),
    (lambda d: d["planner"]["ros__parameters"].update(goal_tolerence=0.01),
     "node planner declares no parameter 'goal_tolerence' (did you mean 'goal_tolerance'?)"),
    (lambda d: d["simulator"]["ros__parameters"].update(goal_tolerance=0.01),  # the planner's, not the simulator's
     "node simulator declares no parameter 'goal_tolerance'"),
    (lambda d: d["/**"]["ros__parameters"].update(robot_nmes=["a"]),
     "/**.ros__parameters.robot_nmes: no node of launch.nodes declares a parameter 'robot_nmes' "
     "(did you mean 'robot_names'?)"),
    (lambda d: d["planner"]["ros__parameters"].update(limits={"p": 1}),  # nested: limits.p
     "declares no parameter 'limits.p'"),
    (lambda d: d["launch"]["nodes"]["planner"].update(respawn_max=-1), "respawn_max must be a whole number"),
    (lambda d: d["launch"].update(respawn_max=1.5), "launch.respawn_max must be a whole number"),
])
def test_unknown_blocks_and_parameters_are_refused_naming_the_key(change, says):
    doc = default_doc()
    change(doc)
    with pytest.raises(ConfigError) as err:
        parse_config(doc, "x.yaml")
    assert says in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_known_names_ros_parameters_and_other_blocks_are_accepted():
    doc = default_doc()
    doc["/**"]["ros__parameters"].update(use_sim_time=True, frame_id="map", fleet_time_limit=1.0)  # some node's
    doc["planner"]["ros__parameters"]["qos_overrides./clock.subscription.depth"] = 5  # rclpy's own
    doc["/planner"] = {"ros__parameters": {"p": 2}}
    doc["recorder"] = {"ros__parameters": {"output": "x"}}  # a disabled node's block
    cfg = parse_config(doc, "x.yaml")
    assert cfg.node_params("planner")["p"] == 2
    for path in sorted((bundled_config().parent).glob("*.yaml")):
        if "launch" in yaml.safe_load(path.read_text()):
            load_config(path)  # every shipped launch config passes


def test_a_node_module_of_unknown_parameters_is_not_checked(tmp_path, monkeypatch):
    (tmp_path / "my_node.py").write_text("import time\ntime.sleep(60)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    doc = default_doc()
    doc["launch"]["nodes"]["mine"] = {"module": "my_node"}
    doc["mine"] = {"ros__parameters": {"anything": 1}}
    doc["/**"]["ros__parameters"]["also_anything"] = 1  # a node of unknown parameters may read it
    parse_config(doc, "x.yaml")


def test_params_file_has_no_aliases_even_for_shared_values(tmp_path):
    doc = default_doc()
    same = [0.0]
    doc["/**"]["ros__parameters"].update(robot_x=same, robot_y=same)  # one object twice
    text = write_params(parse_config(doc, "x.yaml"), tmp_path).read_text()
    assert "&" not in text and "*" not in text.replace("/**", ""), text
    assert yaml.safe_load(text)["/**"]["ros__parameters"]["robot_y"] == [0.0]


def test_aliases_in_a_launch_file_are_one_line(tmp_path):
    """The old launcher read them, wrote them back as aliases, and rcl's parser failed in every node."""
    path = tmp_path / "launch.yaml"
    text = bundled_config().read_text()
    path.write_text(text.replace("robot_x: [0.0]", "robot_x: &zero [0.0]").replace("robot_y: [0.0]", "robot_y: *zero"))
    assert path.read_text() != text
    with pytest.raises(ConfigError, match=r"YAML aliases \(\*name\) are not allowed \(line \d+, column \d+\)"):
        load_config(path)


def test_respawn_settings_and_the_back_off():
    doc = default_doc()
    doc["launch"]["nodes"]["planner"].update(respawn_delay=0.25, respawn_delay_max=1.0)
    cfg = parse_config(doc, "x.yaml")
    planner = next(n for n in cfg.nodes if n.name == "planner")
    assert planner.respawn_max == 5  # bounded by default
    assert [planner.backoff(k) for k in range(5)] == [0.25, 0.5, 1.0, 1.0, 1.0]
    doc["launch"]["respawn_max"] = 0  # 0: unlimited, as before
    assert all(n.respawn_max == 0 for n in parse_config(doc, "x.yaml").nodes)
