"""The live view of ``microdubins view``: a Foxglove WebSocket server for the running stack.

Needs the optional ``foxglove`` extra (foxglove-sdk); nothing here is imported unless the view
is used.  ``scene_update`` draws the ROS-free scene model (``core.scene``) as a
``foxglove.SceneUpdate``, ``goals`` turns goals published from the app into ROS messages, and
``server`` ties the WebSocket server to the ROS graph.
"""
