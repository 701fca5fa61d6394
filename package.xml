<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>microdubins_ros</name>
  <version>0.1.0</version>
  <description>
    Switching-control stack for under-actuated Dubins micro-robots steered by one shared
    magnetic field: exact simulator, minimum-time planner (time-scaling + SQP), MCAP recorder.
  </description>
  <maintainer email="maintainers@microdubins.invalid">microdubins_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key of this file resolves for Jazzy on Ubuntu Noble in ros/rosdistro (rosdep/base.yaml,
       rosdep/python.yaml, jazzy/distribution.yaml): test/test_package_xml.py checks them against
       test/data/rosdep_keys_jazzy_noble.tsv, generated from those files. -->
  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rcl_interfaces</depend>
  <depend>visualization_msgs</depend>
  <depend>lifecycle_msgs</depend>
  <!-- microdubins echo reads message definitions (the field types behind its field selection and array and string options) -->
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pyserial: the field driver writes to the coil amplifier's serial port -->
  <exec_depend>python3-serial</exec_depend>
  <!-- the arena: shapely checks and rasterises polygons, Pillow reads map_server images -->
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- OpenCV (cv2): the camera's rendering, blob detection and calibration; pip users get it
       with setup.py's vision extra (opencv-python-headless) -->
  <exec_depend>python3-opencv</exec_depend>
  <!-- websockets: `microdubins view`'s gate in front of the Foxglove server (client cap, queues) -->
  <exec_depend>python3-websockets</exec_depend>
  <!-- mcap-ros2-support is a pip key; pip brings its dependency mcap, and mcap's lz4 and zstandard. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- tqdm: `microdubins trials`' progress bar (setup.py's campaign extra) -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- No rosdep key exists for these runtime imports (no-key: mcap lz4 zstandard highspy foxglove pyarrow distributed):
       mcap, lz4 and zstandard come with the mcap-ros2-support pip key above (mcap-ros2-support
       requires mcap, mcap requires lz4 and zstandard); highspy (the fleet planner's LP solver)
       has no key at all: `pip install highspy` (or `pip install .`, which installs every
       requirement of setup.py). foxglove (foxglove-sdk, only for `microdubins view`; the
       foxglove_sdk_vendor key is the C++ SDK) is setup.py's optional foxglove extra:
       `pip install foxglove-sdk`. pyarrow (the campaign tables in Parquet) and distributed (Dask,
       for campaigns on a Dask cluster) are setup.py's optional campaign extra:
       `pip install 'microdubins_ros[campaign]'`. -->

  <test_depend>python3-pytest</test_depend>
  <!-- scripts/run-tests.sh runs the suite on two pytest-xdist workers -->
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <!-- the view server test's plain WebSocket client and its SceneUpdate decoding -->
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-protobuf</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
