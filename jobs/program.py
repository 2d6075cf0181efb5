"""One robot's program (:class:`Program`, sampled every 4 ms) and its ``.npz`` file format."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.files import atomic_save_npz, load_npz

from .errors import ProgramError
from .phases import PHASES


@dataclass(frozen=True, eq=False)
class Program:
    """One robot's program, sampled every ``DT_S`` = 4 ms.

    ``t (T,)`` s, ``q (T, 7)`` joint positions in ``joint_names`` order [m | rad],
    ``T_world_tcp (T, 4, 4)`` the planned TCP pose (FK of ``q`` within 0.5 mm / 0.5 deg),
    ``job_id (T,) int32`` (the course being worked or approached; -1 outside any job),
    ``phase (T,) int8`` (index into :data:`PHASES`), ``can_wait (T,) bool`` (False during
    layup: the head must not stop on the part). ``jobs (J, 3) int32`` lists the robot's
    jobs in order as ``[job_id, ply_index, course_index]``.
    """

    robot: str
    t: np.ndarray
    q: np.ndarray
    T_world_tcp: np.ndarray
    job_id: np.ndarray
    phase: np.ndarray
    can_wait: np.ndarray
    joint_names: tuple[str, ...]
    jobs: np.ndarray

    def __post_init__(self):
        n = len(self.t)
        shapes = {"q": (n, len(self.joint_names)), "T_world_tcp": (n, 4, 4), "job_id": (n,),
                  "phase": (n,), "can_wait": (n,)}
        for key, shape in shapes.items():
            if np.shape(getattr(self, key)) != shape:
                raise ProgramError(f"{key} has shape {np.shape(getattr(self, key))}, expected "
                                   f"{shape}", robot=self.robot)

    @property
    def n_steps(self) -> int:
        """Number of 4 ms steps ``T``."""
        return len(self.t)

    @property
    def duration_s(self) -> float:
        """Programme duration in seconds (``(T - 1) * dt``)."""
        return float(self.t[-1]) if len(self.t) else 0.0

    def phase_steps(self) -> dict[str, int]:
        """Number of steps spent in each phase."""
        counts = np.bincount(self.phase, minlength=len(PHASES))
        return {name: int(c) for name, c in zip(PHASES, counts, strict=True)}


def save_program(program: Program, path) -> None:
    """Write ``program`` as a bit-reproducible ``.npz`` (atomic)."""
    atomic_save_npz(path, {
        "t": program.t, "q": program.q, "T_world_tcp": program.T_world_tcp,
        "job_id": program.job_id.astype(np.int32), "phase": program.phase.astype(np.int8),
        "can_wait": program.can_wait.astype(bool),
        "joint_names": np.array(program.joint_names, dtype=np.str_),
        "robot": np.array(program.robot, dtype=np.str_),
        "jobs": program.jobs.astype(np.int32).reshape(-1, 3),
        "phases": np.array(PHASES, dtype=np.str_),
    })


_PROGRAM_KEYS = ("t", "q", "T_world_tcp", "job_id", "phase", "can_wait", "joint_names")


def load_program(path) -> Program:
    """Read a program written by :func:`save_program` (untrusted file: no pickle)."""
    from robots.errors import InputFileError

    data = load_npz(path, required=_PROGRAM_KEYS)
    try:
        names = tuple(str(s) for s in data["joint_names"].tolist())
        robot = str(data["robot"]) if "robot" in data else "robot"
        phase = data["phase"].astype(np.int8)
        if phase.size and (phase.min() < 0 or phase.max() >= len(PHASES)):
            raise InputFileError(f"{path}: phase codes outside 0..{len(PHASES) - 1}")
        jobs = data.get("jobs", np.zeros((0, 3), np.int32)).astype(np.int32).reshape(-1, 3)
        return Program(robot, data["t"].astype(float), data["q"].astype(float),
                       data["T_world_tcp"].astype(float), data["job_id"].astype(np.int32),
                       phase, data["can_wait"].astype(bool), names, jobs)
    except ProgramError as exc:
        raise InputFileError(f"{path}: inconsistent program ({exc})") from None
    except (ValueError, TypeError) as exc:
        raise InputFileError(f"{path}: malformed program arrays ({exc})") from None
