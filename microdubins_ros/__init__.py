"""microdubins_ros: switching control of under-actuated Dubins micro-robots.

``core`` (the model, the planners behind one interface, the simulator and execution logic) and
``bag`` (rosbag2-compatible MCAP files) import no ROS; ``nodes`` holds the rclpy nodes,
``commands`` the ``microdubins`` CLI.
"""

__version__ = "0.1.0"
