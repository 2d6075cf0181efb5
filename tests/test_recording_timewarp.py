"""Time warping of programs by a schedule: states per frame, waits, baselines."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robots.errors import InputFileError
from sim.recording.timewarp import (
    sequential_states,
    unscheduled_states,
    validate_path,
    wait_mask,
    waits_per_robot,
)


@st.composite
def monotone_paths(draw):
    """A random valid schedule path for 2-4 robots."""
    k = draw(st.integers(2, 4))
    counts = np.array(draw(st.lists(st.integers(1, 12), min_size=k, max_size=k)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    state = np.zeros(k, dtype=np.int64)
    states = [state.copy()]
    while np.any(state < counts - 1):
        move = (rng.random(k) < 0.5) & (state < counts - 1)
        if not move.any():
            move[rng.choice(np.flatnonzero(state < counts - 1))] = True
        state = state + move
        states.append(state.copy())
    return np.array(states), counts


@given(monotone_paths())
def test_waits_and_moves_add_up(case):
    """Every move, each robot advances, waits or has finished: the counts add up."""
    path, counts = case
    states = validate_path(path, counts)
    waits = waits_per_robot(states, counts)
    moves = states.shape[0] - 1
    advanced = np.diff(states, axis=0).sum(axis=0)
    np.testing.assert_array_equal(advanced, counts - 1)
    finished_idle = moves - advanced - waits
    # an independent count, move by move: standing still before the end is a wait
    expected_waits = np.zeros(len(counts), dtype=np.int64)
    expected_idle = np.zeros(len(counts), dtype=np.int64)
    for before, after in zip(states[:-1], states[1:], strict=True):
        still = after == before
        expected_waits += still & (before < counts - 1)
        expected_idle += still & (before == counts - 1)
    np.testing.assert_array_equal(waits, expected_waits)
    np.testing.assert_array_equal(finished_idle, expected_idle)
    # a robot that finished never "waits"
    mask = wait_mask(states, counts)
    assert not np.any(mask & (states == counts - 1))


def test_waits_of_a_known_path():
    """Robot 1 waits while robot 0 moves, then robot 0 stands finished while robot 1 moves."""
    states = validate_path([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]], (3, 3))
    np.testing.assert_array_equal(waits_per_robot(states, np.array([3, 3])), [0, 2])


@given(st.lists(st.integers(1, 30), min_size=2, max_size=4))
def test_baselines_are_valid_schedules(counts):
    """The unscheduled and sequential state sequences are valid paths of known length."""
    counts = np.array(counts)
    unscheduled = validate_path(unscheduled_states(counts), counts)
    sequential = validate_path(sequential_states(counts), counts)
    assert unscheduled.shape[0] == counts.max()
    assert sequential.shape[0] == (counts - 1).sum() + 1
    assert waits_per_robot(unscheduled, counts).sum() == 0


@pytest.mark.parametrize(("path", "message"), [
    ([[1, 0], [1, 1], [2, 2]], "not at the origin"),
    ([[0, 0], [1, 1]], "not at the goal"),
    ([[0, 0], [2, 1], [2, 2]], "move 0"),
    ([[0, 0], [0, 0], [1, 1], [2, 2]], "at least"),
    ([[0, 0, 0]], "shape"),
    ("abc", "integer"),
])
def test_bad_paths_are_named(path, message):
    """A malformed path raises InputFileError saying what is wrong."""
    with pytest.raises(InputFileError, match=message):
        validate_path(path, (3, 3), where="schedule.json")
