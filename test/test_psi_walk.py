"""The ψ-walk identity (core/psi_walk.py) against exact propagation, to 1e-12."""
import numpy as np

from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.psi_walk import schedule_from_turns, schedule_turns, walk_displacement
from microdubins_ros.core.schedule import Schedule


def test_walk_displacement_is_what_propagation_gives():
    rng = np.random.default_rng(7)
    for _ in range(50):
        n = int(rng.integers(1, 8))
        states = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        radius, qm, field = rng.uniform(0.2, 2.0, n), rng.uniform(0.5, 2.0, n), float(rng.uniform(0.5, 2.0))
        turns = np.concatenate([[0.0], np.cumsum(rng.uniform(-3, 3, int(rng.integers(1, 12))))])
        sched = schedule_from_turns(turns)
        end = propagate(states, radius, qm, sched.durations, sched.signs.astype(float) * field)
        want = walk_displacement(states, radius, qm * field, turns)
        np.testing.assert_allclose(end[:, :2] - states[:, :2], want, atol=1e-12)
        np.testing.assert_allclose(end[:, 2] - states[:, 2], qm * field * turns[-1], atol=1e-12)


def test_direction_does_not_matter_and_field_off_adds_nothing():
    states, radius, omega = np.array([[0.0, 0.0, 0.3], [1.0, 2.0, -1.0]]), np.array([1.0, 0.5]), np.array([1.0, 1.7])
    there_and_back = walk_displacement(states, radius, omega, [0.0, 2.0, 0.0])
    twice = 2 * walk_displacement(states, radius, omega, [0.0, 2.0])
    np.testing.assert_allclose(there_and_back, twice, atol=1e-15)
    with_rest = Schedule(np.array([1.0, 2.0, 0.5]), np.array([1, 0, -1]))
    np.testing.assert_allclose(schedule_turns(with_rest), [0.0, 1.0, 1.0, 0.5])
