"""The rclpy side: one module per node (simulator, planner, recorder), the one entry point
(``runner``), parameters from frozen dataclasses, QoS profiles, message helpers and a client."""
