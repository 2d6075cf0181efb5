"""Load and save coordination spaces: ``.npy`` (one 2-D matrix) and ``.npz``.

``.npz`` layout (written by ``save_space``): ``step_counts`` ``int64 (k,)``, one
``pair_{a}_{b}`` ``bool (n_a, n_b)`` per colliding pair (a < b), optional ``can_wait_{r}``
``bool (n_r,)``. A ``.npz`` holding one 2-D array (any name) is read as a 2-robot matrix.

The scheduler knows nothing of run directories: ``sim.rundir.load_run_space`` reads one into
a :class:`CoordinationSpace`. Every file is untrusted: no pickle.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from robots.errors import InputFileError
from robots.files import atomic_save_npz, load_npy, load_npz

from .errors import ScheduleInputError
from .space import CoordinationSpace

_PAIR = re.compile(r"^pair_(\d+)_(\d+)$")
_WAIT = re.compile(r"^can_wait_(\d+)$")


def save_space(space: CoordinationSpace, path: str | os.PathLike) -> Path:
    """Write ``space`` as a bit-reproducible ``.npz`` (atomic)."""
    arrays: dict[str, np.ndarray] = {"step_counts": np.array(space.step_counts, dtype=np.int64)}
    for (a, b), m in space.pair_matrices.items():
        arrays[f"pair_{a}_{b}"] = m
    for r, mask in enumerate(space.can_wait):
        arrays[f"can_wait_{r}"] = mask
    return atomic_save_npz(path, arrays)


def load_space(path: str | os.PathLike) -> CoordinationSpace:
    """A coordination space from a ``.npy`` or a ``.npz`` file (clear errors)."""
    p = Path(path)
    if p.is_dir():
        raise InputFileError(f"{p}: a directory; expected a .npy matrix or a .npz space (read a "
                             "run directory with `sim schedule` or sim.rundir.load_run_space)")
    if not p.exists():
        raise InputFileError(f"{p}: no such file or run directory")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            return CoordinationSpace.from_matrix(_matrix(load_npy(p), p))
        if suffix == ".npz":
            return _from_npz(load_npz(p), p)
    except ScheduleInputError as exc:
        raise ScheduleInputError(f"{p}: {exc}") from None
    raise InputFileError(f"{p}: expected a .npy matrix or a .npz space")


def _matrix(arr: np.ndarray, where: Path) -> np.ndarray:
    if arr.dtype == object:  # pragma: no cover - allow_pickle=False already refuses these
        raise InputFileError(f"{where}: object arrays are not accepted")
    return arr


def _from_npz(arrays: dict[str, np.ndarray], where: Path) -> CoordinationSpace:
    pairs = {}
    waits = {}
    for name, arr in arrays.items():
        if m := _PAIR.match(name):
            pairs[(int(m.group(1)), int(m.group(2)))] = arr
        elif m := _WAIT.match(name):
            waits[int(m.group(1))] = arr
    if "step_counts" not in arrays:
        two_d = [a for a in arrays.values() if a.ndim == 2]
        if len(arrays) == 1 and len(two_d) == 1:
            return CoordinationSpace.from_matrix(two_d[0])
        raise ScheduleInputError(
            f"expected 'step_counts' and 'pair_a_b' arrays (or one 2-D matrix); found "
            f"{sorted(arrays)}"
        )
    counts_arr = np.asarray(arrays["step_counts"])
    if counts_arr.ndim != 1 or not np.issubdtype(counts_arr.dtype, np.integer):
        raise ScheduleInputError(f"step_counts: expected int (k,), got {counts_arr.dtype} "
                                 f"{counts_arr.shape}")
    counts = tuple(int(n) for n in counts_arr)
    # Declared counts must be backed by arrays in the file: a tiny file declaring 3e9 steps
    # would otherwise allocate gigabytes of wait masks before anything fails.
    for r, n in enumerate(counts):
        backed = [m.shape[0] for (a, _), m in pairs.items() if a == r and m.ndim == 2]
        backed += [m.shape[1] for (_, b), m in pairs.items() if b == r and m.ndim == 2]
        if r in waits and waits[r].ndim == 1:
            backed.append(waits[r].shape[0])
        if n not in backed:
            raise ScheduleInputError(
                f"step_counts[{r}] = {n} is not backed by any array of robot {r} in the file "
                f"(its pair matrices / can_wait_{r} have lengths {sorted(set(backed))})")
    bad = [r for r in waits if not 0 <= r < len(counts)]
    if bad:
        raise ScheduleInputError(f"can_wait_{bad[0]}: no robot {bad[0]} in {len(counts)} robots")
    can_wait = [waits.get(r) for r in range(len(counts))]
    return CoordinationSpace(counts, pairs, can_wait)
