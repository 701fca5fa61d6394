"""microdubins_ros: switching control of under-actuated Dubins micro-robots.

The math (``model``, ``schedule``, ``propagation``, ``planner``, ``dubins``, ``rendezvous``,
``coverage``) imports no ROS; the ``nodes`` subpackage holds thin rclpy shells over it.
"""

__version__ = "0.1.0"
