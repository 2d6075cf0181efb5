"""Controller export: one joint-trajectory CSV per robot at 4 ms with named interlock events.

Format (``controller/robot{k}.csv``; plain CSV, one header line, one row per 4 ms tick)::

    t_s,step,<rail>,<j1>,...,<j6>,event

- ``t_s``: seconds from the cell's common start; ``step``: the program step executed
  (fractional while time-scaled); then the joint positions in ``[rail, j1..j6]`` order.
- The rail axis is the unit's linear carriage axis, in metres along its rail (world ``x`` for
  the preset cells), exported as the first joint. On a UR10 controller it is an external axis
  driven by the cell PLC (or an ABB/KUKA external linear axis, E1); its column is
  synchronised sample by sample with the arm's six joints, in radians.
- ``event``: empty, or ``;``-separated named events: ``WAIT IL<n> robot<b> passed <t>`` on the
  tick where this robot reaches the interlock's hold step (it may go on only once it has the
  signal), ``SIGNAL IL<n>`` on the tick where this robot passes the step its partner waits
  for. Interlocks are numbered as in ``interlocks.json``.

Numbers are written with ``repr`` (shortest exact round trip), so ``read_controller_csv``
gives back the same float64 values bit for bit.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import NamedTuple

import numpy as np

from robots.errors import InputFileError


class ControllerTrajectory(NamedTuple):
    """A CSV read back: ``t (T,)``, ``step (T,)``, ``q (T, 7)``, joint names, events."""

    t: np.ndarray
    step: np.ndarray
    q: np.ndarray
    joint_names: tuple
    events: tuple


def _events(robot: int, step: np.ndarray, interlocks) -> list[list[str]]:
    out: list[list[str]] = [[] for _ in range(len(step))]
    for n, il in enumerate(interlocks):
        if il.waiter == robot:
            hit = np.flatnonzero(step >= il.enter_step - 1)
            if hit.size:
                out[int(hit[0])].append(f"WAIT IL{n} robot{il.signaller} passed "
                                        f"{il.passed_step}")
        if il.signaller == robot:
            hit = np.flatnonzero(step >= il.passed_step + 1)
            if hit.size:
                out[int(hit[0])].append(f"SIGNAL IL{n}")
    return out


def float_texts(a: np.ndarray) -> list[str]:
    """``repr`` of every value of ``a`` (row-major): the shortest text that reads back as the
    same float64 (one conversion per number, shared by the CSV and URScript writers)."""
    return list(map(repr, np.asarray(a, dtype=np.float64).ravel().tolist()))


def write_controller_csv(path: str | Path, robot: int, t: np.ndarray, step: np.ndarray,
                         q: np.ndarray, joint_names, interlocks,
                         q_text: list[str] | None = None) -> Path:
    """Write one robot's trajectory CSV (atomic); see the module text for the format.
    ``q_text``: :func:`float_texts` of ``q`` when the caller has it already."""
    from robots.files import atomic_write_text

    q = np.asarray(q, dtype=np.float64)
    n_j = q.shape[1] if q.ndim == 2 else 0
    qt = float_texts(q) if q_text is None else q_text
    if len(qt) != len(t) * n_j:
        raise ValueError(f"q_text has {len(qt)} values, expected {len(t) * n_j}")
    tt, st = float_texts(t), float_texts(step)
    events = _events(robot, np.asarray(step), interlocks)
    # csv.writer would write the same bytes: no field holds a comma, quote or newline
    if any(c in str(name) for name in joint_names for c in ',"\r\n'):
        raise ValueError(f"joint names {joint_names} must not hold commas, quotes or newlines")
    head = ",".join(["t_s", "step", *joint_names, "event"])
    rows = [",".join((tt[i], st[i], *qt[i * n_j:(i + 1) * n_j], ";".join(events[i])))
            for i in range(len(t))]
    return atomic_write_text(Path(path), "\n".join([head, *rows]) + "\n")


def read_controller_csv(path: str | Path, max_bytes: int = 1 << 30) -> ControllerTrajectory:
    """Read a controller CSV back (``InputFileError`` naming the file and line)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: controller CSV not found")
    if path.stat().st_size > max_bytes:
        raise InputFileError(f"{path}: larger than {max_bytes} bytes")
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:2] != ["t_s", "step"] or rows[0][-1] != "event":
        raise InputFileError(f"{path}: header must be t_s,step,<joints>,event")
    names = tuple(rows[0][2:-1])
    data = []
    events = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(rows[0]):
            raise InputFileError(f"{path}: line {n} has {len(row)} fields, expected "
                                 f"{len(rows[0])}")
        try:
            data.append([float(x) for x in row[:-1]])
        except ValueError:
            raise InputFileError(f"{path}: line {n} holds a field that is not a number") from None
        events.append(tuple(e for e in row[-1].split(";") if e))
    arr = np.array(data, dtype=np.float64).reshape(-1, len(names) + 2)
    return ControllerTrajectory(arr[:, 0], arr[:, 1], arr[:, 2:], names, tuple(events))
