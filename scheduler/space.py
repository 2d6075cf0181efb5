"""The coordination space of k robots: step counts, pairwise collision matrices, wait masks.

The n-D collision tensor is the OR of the pairwise matrices broadcast over the other axes, so
it is never stored: ``collides(state)`` looks the pairs up, and ``dense()`` builds the tensor
only on request (refused, with the memory it would need, when too large).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ._checks import as_collision_matrix, wait_masks
from .errors import ScheduleInputError, SpaceTooLargeError


@dataclass(frozen=True)
class CoordinationSpace:
    """k >= 2 robots; robot r has ``step_counts[r]`` steps of 4 ms.

    ``pair_matrices[(a, b)]`` (a < b): ``bool (n_a, n_b)``, True = robot a at its step i and
    robot b at its step j collide; a missing pair never collides. ``can_wait[r]``:
    ``bool (n_r,)``, whether robot r may pause at step s (default everywhere; a robot's last
    step always allows waiting, it has finished). Inputs are checked and normalised.
    """

    step_counts: tuple[int, ...]
    pair_matrices: Mapping[tuple[int, int], np.ndarray]
    can_wait: tuple[np.ndarray, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        counts = tuple(int(n) for n in self.step_counts)
        if len(counts) < 2:
            raise ScheduleInputError(f"a coordination space needs >= 2 robots, got {counts}")
        if any(n < 1 for n in counts):
            raise ScheduleInputError(f"every robot needs >= 1 step, got step counts {counts}")
        pairs: dict[tuple[int, int], np.ndarray] = {}
        for key, matrix in dict(self.pair_matrices).items():
            try:
                a, b = (int(x) for x in key)
            except (TypeError, ValueError):
                raise ScheduleInputError(
                    f"pair key {key!r}: expected (a, b) robot indices"
                ) from None
            if not (0 <= a < len(counts) and 0 <= b < len(counts)) or a == b:
                raise ScheduleInputError(
                    f"pair ({a}, {b}): robot indices must differ and lie in [0, {len(counts)})"
                )
            m = as_collision_matrix(matrix, f"collision matrix of robots ({a}, {b})")
            if a > b:
                a, b, m = b, a, np.ascontiguousarray(m.T)
            if m.shape != (counts[a], counts[b]):
                raise ScheduleInputError(
                    f"collision matrix of robots ({a}, {b}): shape {m.shape} does not match "
                    f"their step counts ({counts[a]}, {counts[b]})"
                )
            if (a, b) in pairs:
                raise ScheduleInputError(f"pair ({a}, {b}) given twice")
            pairs[(a, b)] = m
        object.__setattr__(self, "step_counts", counts)
        object.__setattr__(self, "pair_matrices", dict(sorted(pairs.items())))
        object.__setattr__(self, "can_wait", wait_masks(self.can_wait, counts))

    @classmethod
    def from_matrix(cls, collision: np.ndarray, can_wait: Sequence[object] | None = None
                    ) -> CoordinationSpace:
        """The 2-robot space of one collision matrix ``bool (n1, n2)``."""
        c = as_collision_matrix(collision)
        return cls(c.shape, {(0, 1): c}, can_wait)

    @property
    def n_robots(self) -> int:
        return len(self.step_counts)

    @property
    def origin(self) -> tuple[int, ...]:
        return (0,) * self.n_robots

    @property
    def goal(self) -> tuple[int, ...]:
        return tuple(n - 1 for n in self.step_counts)

    @property
    def n_cells(self) -> int:
        return int(np.prod(np.array(self.step_counts, dtype=np.float64)))

    @property
    def matrix(self) -> np.ndarray:
        """The collision matrix of a 2-robot space (all free when no pair was given)."""
        if self.n_robots != 2:
            raise ScheduleInputError(f"matrix: this space has {self.n_robots} robots, not 2")
        m = self.pair_matrices.get((0, 1))
        return m if m is not None else np.zeros(self.step_counts, dtype=np.bool_)

    def collides(self, state: Sequence[int]) -> bool:
        """True when any robot pair collides at ``state`` (one step index per robot)."""
        return any(m[state[a], state[b]] for (a, b), m in self.pair_matrices.items())

    def collides_many(self, states: np.ndarray) -> np.ndarray:
        """``bool (S,)`` collisions of ``states`` ``int (S, k)`` (indices must be in bounds)."""
        states = np.asarray(states, dtype=np.int64)
        out = np.zeros(states.shape[0], dtype=np.bool_)
        for (a, b), m in self.pair_matrices.items():
            out |= m[states[:, a], states[:, b]]
        return out

    def dense_bytes(self) -> int:
        return self.n_cells

    def dense(self, max_bytes: int = 1 << 30) -> np.ndarray:
        """The full collision tensor ``bool (n_0, ..., n_{k-1})``; refused above ``max_bytes``."""
        need = self.dense_bytes()
        if need > max_bytes:
            raise SpaceTooLargeError(
                f"dense collision tensor {'x'.join(map(str, self.step_counts))} needs "
                f"{need / 2**30:.2f} GiB (limit {max_bytes / 2**30:.2f} GiB); solvers use the "
                "pairwise matrices instead"
            )
        k = self.n_robots
        out = np.zeros(self.step_counts, dtype=np.bool_)
        for (a, b), m in self.pair_matrices.items():
            shape = [1] * k
            shape[a], shape[b] = self.step_counts[a], self.step_counts[b]
            out |= m.reshape(shape)
        return out

    def pairs(self) -> list[tuple[int, int]]:
        """All robot pairs (a < b), given or not."""
        return list(itertools.combinations(range(self.n_robots), 2))
