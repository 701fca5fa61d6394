"""Pause/resume services like rosbag2's recorder and player offer, with standard types.

rosbag2's own ``rosbag2_interfaces`` are not installable from PyPI, so each service uses the
standard type with the same request/response meaning:

=================  ==============================  ==========================================
service            rosbag2_interfaces type         here
=================  ==============================  ==========================================
``~/pause``        ``Pause`` (empty / empty)       ``std_srvs/srv/Empty``
``~/resume``       ``Resume`` (empty / empty)      ``std_srvs/srv/Empty``
``~/toggle_paused````TogglePaused`` (empty/empty)  ``std_srvs/srv/Empty``
``~/is_paused``    ``IsPaused`` (-> bool paused)   ``std_srvs/srv/Trigger`` (success = paused)
=================  ==============================  ==========================================
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from std_srvs.srv import Empty, Trigger


def add_pause_services(node: Any, set_paused: Callable[[bool], None],
                       is_paused: Callable[[], bool], what: str,
                       describe: Callable[[bool], str] | None = None) -> list[Any]:
    """Create ``~/pause``, ``~/resume``, ``~/toggle_paused`` and ``~/is_paused`` on ``node``;
    ``set_paused(flag)`` does the work, logged as "Pausing WHAT." / "Resuming WHAT.".
    ``describe(paused)`` is ``is_paused``'s message (default "paused" / "running")."""
    log = node.get_logger()

    def change(paused: bool) -> None:
        set_paused(paused)
        log.info(f"{'Pausing' if paused else 'Resuming'} {what}.")

    def pause(request: Any, response: Any) -> Any:
        change(True)
        return response

    def resume(request: Any, response: Any) -> Any:
        change(False)
        return response

    def toggle(request: Any, response: Any) -> Any:
        change(not is_paused())
        return response

    def query(request: Any, response: Any) -> Any:
        response.success = bool(is_paused())
        response.message = describe(response.success) if describe is not None else \
            ("paused" if response.success else "running")
        return response

    return [node.create_service(Empty, "~/pause", pause),
            node.create_service(Empty, "~/resume", resume),
            node.create_service(Empty, "~/toggle_paused", toggle),
            node.create_service(Trigger, "~/is_paused", query)]
