"""Errors of the scheduler: bad matrices or masks, blocked endpoints, no schedule at all.

All derive from :class:`robots.errors.FibreSimError`, so the CLI prints the message and exits
with the error's ``exit_code`` (2 for bad input, 3 when no collision-free schedule exists).
"""

from __future__ import annotations

from robots.errors import FibreSimError


class SchedulerError(FibreSimError):
    """Base of the scheduler's errors (bad input: exit status 2)."""


class ScheduleInputError(SchedulerError):
    """A collision matrix, coordination space, wait mask or option is malformed."""


class SpaceTooLargeError(SchedulerError):
    """A dense tensor or a solver's table would not fit the memory allowed for it."""


class UnsupportedOptionError(SchedulerError):
    """A solver was asked for something it does not do (for example wait masks)."""


class NoScheduleError(SchedulerError):
    """No collision-free schedule exists (exit status 3).

    ``farthest_state`` is the reachable state that got farthest (largest sum of step indices),
    ``None`` when even the start is blocked; ``reason`` says why in a few words.
    """

    exit_code = 3

    def __init__(self, message: str, farthest_state: tuple[int, ...] | None = None,
                 step_counts: tuple[int, ...] | None = None) -> None:
        super().__init__(message)
        self.farthest_state = farthest_state
        self.step_counts = step_counts
