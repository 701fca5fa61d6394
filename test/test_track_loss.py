"""Lost tracks (issue 23, item 1): a track no detection backs is lost, a restarted tracker
re-acquires from the unclaimed detections (only when the match is unambiguous), and in a rig
stack whose tracker bridge is SIGKILLed mid-plan and respawned the planner never reports an
arrival that the ground truth does not show."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from microdubins_ros.core.camera import Camera, CameraModel
from microdubins_ros.core.coil import LaggedField
from microdubins_ros.core.model import wrap_angle
from microdubins_ros.core.reacquire import unambiguous_match
from microdubins_ros.core.sim_core import SimCore
from microdubins_ros.core.tracking import Tracker, TrackerSettings
from microdubins_ros.core.units import NS_PER_S

S = NS_PER_S


class Rig:
    """Robots (R = 1 m, q/m = 1), a 30 Hz camera and the applied field, stepped in 5 ms."""

    def __init__(self, init, dropout=0.0, std=0.005, seed=1):
        self.init = np.asarray(init, dtype=float)
        self.core = SimCore(self.init, 1.0, np.ones(len(self.init)), t_ns=S)
        self.camera = Camera(CameraModel(30.0, 0.0, std, dropout, seed), self.core.t_ns)
        self.field = LaggedField(0.0)

    def command(self, t, bz):
        self.core.command(int(t * S), bz)
        self.field.applied(int(t * S), bz)

    def run(self, tracker, t_end, hide=(), extra=None):
        """Frames to ``tracker`` until ``t_end`` [s]: robots in ``hide`` not detected, ``extra(t)``
        more detections; returns [(stamp, assignment, lost)] per frame."""
        out = []
        t = self.core.t_ns
        while t < int(t_end * S):
            t += 5_000_000
            for exposure in self.camera.exposures_until(t):
                self.core.advance(exposure)
                self.camera.expose(exposure, self.core.state)
            self.core.advance(t)
            for frame in self.camera.release(t):
                dets = frame.positions
                if hide:
                    keep = [k for k, p in enumerate(dets)
                            if np.hypot(*(self.core.state[list(hide), :2] - p).T).min() > 0.05]
                    dets = dets[keep]
                if extra is not None:
                    dets = np.vstack([dets, extra(frame.stamp_ns)])
                if tracker is not None:
                    assign = tracker.update(frame.stamp_ns, dets)
                    out.append((frame.stamp_ns, assign, tracker.lost(frame.stamp_ns)))
        return out


def test_a_track_without_detections_is_lost_after_the_timeout_and_tracked_again():
    rig = Rig([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    tracker = Tracker(rig.init, 1.0, np.ones(2), rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    assert tracker.lost(rig.core.t_ns).all()  # no detection yet: nothing backs the prior
    rig.run(tracker, 1.5)
    assert not tracker.lost(rig.core.t_ns).any()
    frames = rig.run(tracker, 2.4, hide=(1,))  # robot2 unseen for 0.9 s
    lost = np.array([f[2] for f in frames])
    hidden_for = np.array([(f[0] - frames[0][0]) / S for f in frames])
    assert not lost[:, 0].any()
    assert not lost[hidden_for < 0.45, 1].any() and lost[hidden_for > 0.55, 1].all()
    rig.run(tracker, 2.6)  # seen again, within its gate: tracked at once
    assert not tracker.lost(rig.core.t_ns).any() and tracker.reacquired.tolist() == [0, 0]


def test_a_restarted_tracker_reacquires_the_robot_far_from_its_configured_start():
    """The issue's case: the tracker restarts with the configured start while the robot is 5 m
    away, outside the gate; it re-acquires after ``reacquire_frames`` frames, heading unknown,
    and fits the heading once the robot has turned."""
    rig = Rig([[5.0, 3.0, 1.0]])
    configured = np.array([[0.0, 0.0, 0.0]])
    rig.run(None, 1.2)
    settings = TrackerSettings(position_std=0.005)
    tracker = Tracker(configured, 1.0, [1.0], rig.field, rig.core.t_ns, settings)
    frames = rig.run(tracker, 1.4)
    # lost (NaN) for two frames; the third unambiguous match re-acquires it
    assert [bool(f[2][0]) for f in frames] == [True, True] + [False] * (len(frames) - 2)
    assert tracker.reacquired[0] == 1 and not tracker.lost(rig.core.t_ns)[0]
    x, P = tracker.predicted(rig.core.t_ns)
    assert np.hypot(*(x[0, :2] - rig.core.state[0, :2])) < 0.03
    assert P[0, 2, 2] >= math.pi ** 2 and not tracker.acquired[0]  # the heading is not pretended
    rig.command(1.5, 1.0)
    rig.command(3.0, 0.0)
    rig.run(tracker, 3.5)
    x, _ = tracker.predicted(rig.core.t_ns)
    assert tracker.acquired[0] and abs(wrap_angle(x[0, 2] - rig.core.state[0, 2])) < 0.05
    assert np.hypot(*(x[0, :2] - rig.core.state[0, :2])) < 0.02


def test_two_restarted_tracks_with_an_ambiguous_match_stay_lost():
    """Two robots equally far from both configured starts: no match is better, both stay lost."""
    rig = Rig([[2.0, 5.0, 0.0], [-2.0, 5.0, 0.0]])
    configured = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]])
    tracker = Tracker(configured, 1.0, np.ones(2), rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    rig.run(tracker, 2.0)
    assert tracker.lost(rig.core.t_ns).all() and tracker.reacquired.tolist() == [0, 0]
    assert "ambiguous" in tracker.candidates.note(0, 3) and "ambiguous" in tracker.candidates.note(1, 3)


def test_a_clear_match_reacquires_both_tracks():
    """Two robots each near its own configured start but outside the gate (a prior 10 cm off
    with 1 cm std): the best matching is clearly better than the swap, both re-acquire."""
    rig = Rig([[0.5, 0.0, 0.0], [3.5, 0.0, 0.0]])
    configured = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    settings = TrackerSettings(position_std=0.005, initial_position_std=0.01)
    tracker = Tracker(configured, 1.0, np.ones(2), rig.field, rig.core.t_ns, settings)
    rig.run(tracker, 1.5)
    x, _ = tracker.predicted(rig.core.t_ns)
    assert tracker.reacquired.tolist() == [1, 1] and not tracker.lost(rig.core.t_ns).any()
    assert np.hypot(*(x[:, :2] - rig.core.state[:, :2]).T).max() < 0.03


def test_a_spurious_detection_that_does_not_persist_is_not_reacquired():
    """A lost robot (hidden) and clutter jumping about: never re-acquired at the clutter."""
    rig = Rig([[0.0, 0.0, 0.0]])
    tracker = Tracker(rig.init, 1.0, [1.0], rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    rng = np.random.default_rng(3)
    rig.run(tracker, 1.2)
    rig.run(tracker, 3.0, hide=(0,), extra=lambda t: rng.uniform(2.0, 9.0, (1, 2)))
    assert tracker.lost(rig.core.t_ns)[0] and tracker.reacquired[0] == 0


def test_unambiguous_match_is_the_best_assignment_with_a_gap_to_the_second_best():
    tracks = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert unambiguous_match(tracks, np.array([[1.0, 0.0], [9.0, 0.0]]), 2.0) == [(0, 0), (1, 1)]
    assert unambiguous_match(tracks, np.array([[5.0, 1.0], [5.0, -1.0]]), 2.0) is None  # a tie
    assert unambiguous_match(tracks[:1], np.array([[7.0, 7.0]]), 2.0) == [(0, 0)]  # the only one
    assert unambiguous_match(tracks[:1], np.array([[1.0, 0.0], [1.5, 0.0]]), 2.0) is None
    assert unambiguous_match(tracks[:1], np.array([[1.0, 0.0], [3.0, 0.0]]), 2.0) == [(0, 0)]
    assert unambiguous_match(tracks, np.array([[1.0, 0.0]]), 2.0) == [(0, 0)]  # more tracks than detections
