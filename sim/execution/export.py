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
import io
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


def write_controller_csv(path: str | Path, robot: int, t: np.ndarray, step: np.ndarray,
                         q: np.ndarray, joint_names, interlocks) -> Path:
    """Write one robot's trajectory CSV (atomic); see the module text for the format."""
    from robots.files import atomic_write_text

    q = np.asarray(q, dtype=np.float64)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t_s", "step", *joint_names, "event"])
    events = _events(robot, np.asarray(step), interlocks)
    for i in range(len(t)):
        w.writerow([repr(float(t[i])), repr(float(step[i])),
                    *(repr(float(x)) for x in q[i]), ";".join(events[i])])
    return atomic_write_text(Path(path), buf.getvalue())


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
