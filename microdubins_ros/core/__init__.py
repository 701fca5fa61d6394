"""The ROS-free core: the model, schedules, exact propagation, the planners and their bounds,
rendezvous, coverage, the simulator core, the field-command queue and the execution logic.

Nothing here imports rclpy or a message package (``test/test_layers.py`` checks it), so the
planners run in any Python program and the nodes are thin shells over these modules.
"""
