"""Exposure → /robots/poses latency of a running stack, seen from a subscriber (issue 18).

What stamps what: the simulator renders a frame at its exposure (the image's header stamp,
mid-exposure, sim time) and publishes it ``camera_latency`` later; the camera detector publishes
/camera/detections stamped with that image stamp; the tracker bridge, on each detection frame,
publishes one /robots/poses stamped with its own clock's now (the estimate predicted from the
exposure to now).  So for each /robots/poses message, matched to the detection frame that
produced it (the oldest not yet matched one published before it):

* sim: the pose's stamp − the exposure stamp (includes the configured ``camera_latency``);
* wall: the wall instant the sim clock passed the exposure (interpolated between /clock
  messages' source timestamps) → the pose's source timestamp (published) and → its reception
  here (received); and the detections' source timestamp − the exposure's (exposure → detections).

The detector's processing time per frame comes from its /diagnostics (``processing_ms_mean`` and
``processing_ms_max`` of each one-second period).
"""
from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

DETECTOR_STATUS = "microdubins/camera_detector"


class LatencyProbe:
    """Subscribes to /clock, /camera/detections, /robots/poses and /diagnostics on ``node``."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rosgraph_msgs.msg import Clock

        from microdubins_ros.nodes import qos
        self.lock = threading.Lock()
        self.clock: list[tuple[int, int]] = []       # (sim ns, source wall ns)
        self.detections: list[tuple[int, int]] = []  # (exposure stamp ns, source wall ns)
        self.poses: list[tuple[int, int, int]] = []  # (stamp ns, source wall ns, received wall ns)
        self.diag: list[tuple[float, float, int, int]] = []  # (mean ms, max ms, period frames, skipped total)
        node.create_subscription(Clock, "/clock", self._on_clock, qos.CLOCK)
        node.create_subscription(PoseArray, "/camera/detections", self._on_detections, qos.STATE, raw=True)
        node.create_subscription(PoseArray, "/robots/poses", self._on_poses, qos.STATE, raw=True)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos.DIAGNOSTICS)

    @staticmethod
    def _header_ns(data: bytes) -> int:
        sec, nsec = np.frombuffer(data, dtype="<i4", count=2, offset=4)  # CDR header, then the stamp
        return int(sec) * 1_000_000_000 + int(np.uint32(nsec))

    def _on_clock(self, msg: Any, info: Any) -> None:
        with self.lock:
            self.clock.append((msg.clock.sec * 1_000_000_000 + msg.clock.nanosec, info["source_timestamp"]))

    def _on_detections(self, data: bytes, info: Any) -> None:
        with self.lock:
            self.detections.append((self._header_ns(data), info["source_timestamp"]))

    def _on_poses(self, data: bytes, info: Any) -> None:
        now = time.time_ns()
        with self.lock:
            self.poses.append((self._header_ns(data), info["source_timestamp"], now))

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name.startswith(DETECTOR_STATUS):
                v = {kv.key: kv.value for kv in st.values}
                try:
                    row = (float(v["processing_ms_mean"]), float(v["processing_ms_max"]), int(v["period_frames"]),
                           int(v["frames_skipped"]))
                except (KeyError, ValueError):
                    continue
                with self.lock:
                    self.diag.append(row)

    def matched(self) -> tuple[np.ndarray, int]:
        """Rows (exposure, pose stamp, exposure wall, detections source, pose source, pose received)
        [ns] of the poses matched to a detection frame, and how many poses found more than one
        unmatched frame waiting (an ambiguous match: the oldest was taken)."""
        with self.lock:
            clock = np.array(self.clock, dtype=np.int64).reshape(-1, 2)
            dets, poses = list(self.detections), list(self.poses)
        order = np.argsort(clock[:, 0], kind="stable")
        clock = clock[order]
        rows, ambiguous, i, waiting = [], 0, 0, []
        for stamp, src, recv in sorted(poses, key=lambda p: p[1]):
            while i < len(dets) and dets[i][1] <= src:
                waiting.append(dets[i])
                i += 1
            if not waiting:
                continue  # a pose with no new frame (the bridge's silence timer)
            ambiguous += len(waiting) > 1
            exposure, det_src = waiting.pop(0)
            rows.append((exposure, stamp, det_src, src, recv))
        if not rows or len(clock) < 2:
            return np.zeros((0, 6), dtype=np.int64), ambiguous
        r = np.array(rows, dtype=np.int64)
        wall = np.interp(r[:, 0].astype(float), clock[:, 0].astype(float), clock[:, 1].astype(float))
        return np.column_stack([r[:, 0], r[:, 1], wall.astype(np.int64), r[:, 2], r[:, 3], r[:, 4]]), ambiguous

    def report(self) -> str:
        """The figures as text: median / p95 / max [ms] of each latency, and the detector's times."""
        m, ambiguous = self.matched()
        with self.lock:
            n_dets, n_poses, diag = len(self.detections), len(self.poses), np.array(self.diag).reshape(-1, 4)
            clock = np.array(self.clock, dtype=float).reshape(-1, 2)
        lines = []
        if len(clock) > 1 and len(m) > 1:
            sim_s, wall_s = np.ptp(clock[:, 0]) * 1e-9, np.ptp(clock[:, 1]) * 1e-9
            exposures = np.ptp(m[:, 0]) * 1e-9
            gaps = np.diff(np.unique(m[:, 0])).astype(float) * 1e-9
            period = float(np.min(gaps)) if len(gaps) else np.nan  # the camera's period (some frames are consecutive)
            missing = int(np.sum(np.maximum(np.rint(gaps / period) - 1, 0))) if len(gaps) else 0
            lines.append(f"sim clock: {sim_s:.0f} sim s in {wall_s:.0f} wall s (effective real-time factor "
                         f"{sim_s / wall_s:.3f}); {len(m) / exposures:.1f} detection frames per sim second; "
                         f"{missing} exposures of the {1 / period:.0f} Hz grid without a detection frame")
        lines += [f"latency: {len(m)} /robots/poses matched to a detection frame ({n_poses} poses, {n_dets} "
                 f"detection frames received; {ambiguous} matches with more than one frame waiting)"]

        def stat(name: str, ns: np.ndarray) -> None:
            ms = ns.astype(float) * 1e-6
            q = np.percentile(ms, [50, 95, 100]) if len(ms) else [np.nan] * 3
            lines.append(f"  {name:44s} median {q[0]:7.1f}  p95 {q[1]:7.1f}  max {q[2]:7.1f} ms")
        if len(m):
            stat("sim: exposure -> pose stamp", m[:, 1] - m[:, 0])
            stat("wall: exposure -> detections published", m[:, 3] - m[:, 2])
            stat("wall: detections -> poses published", m[:, 4] - m[:, 3])
            stat("wall: exposure -> poses published", m[:, 4] - m[:, 2])
            stat("wall: exposure -> poses received", m[:, 5] - m[:, 2])
        if len(diag):
            busy = diag[diag[:, 2] > 0]
            lines.append(f"  detector /diagnostics, {len(busy)} one-second periods ({int(busy[:, 2].sum())} frames): "
                         f"processing_ms_mean median {np.median(busy[:, 0]):.2f}, p95 "
                         f"{np.percentile(busy[:, 0], 95):.2f}; processing_ms_max median {np.median(busy[:, 1]):.2f}, "
                         f"max {busy[:, 1].max():.2f} ms; frames skipped (total) {int(diag[-1, 3])}")
        return "\n".join(lines)
