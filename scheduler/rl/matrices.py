"""Where an environment's collision matrices come from: a generator or a dataset of matrices.

Every source draws ``bool (n1, n2)`` matrices (True = collision) from a
``numpy.random.Generator``: the source's random generator, the real-like blob generator, or a
dataset of matrices (any sequence of bool arrays, an ``.npz`` of 2-D arrays, an ``.npy``
holding one matrix or a stack, or a folder of ``.npy`` files, e.g. exported by ``sim export``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.files import load_npy, load_npz

from .errors import MatrixDatasetError


@dataclass(frozen=True)
class SourceRandomMatrices:
    """The source's generator: n1, n2 uniform in ``[n_min, n_max]``, clusters of 7 points."""

    n_min: int = 30
    n_max: int = 40

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        from scheduler import source_random_matrix

        return source_random_matrix(rng, n_min=self.n_min, n_max=self.n_max)


@dataclass(frozen=True)
class RealLikeMatrices:
    """``scheduler.reallike_matrix`` with the longer side log-uniform in ``[n_min, n_max]``.

    The shorter side is that times a ratio uniform in ``[1 - aspect_jitter, 1]`` (default down
    to 1/3, like two robots of 1000 and 3000 steps) and the collision fraction is uniform in
    ``collision_fraction``; used to train the egocentric agent on small matrices.
    """

    n_min: int = 64
    n_max: int = 512
    collision_fraction: tuple[float, float] = (0.3, 0.5)
    aspect_jitter: float = 0.67

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        from scheduler import reallike_matrix

        n = int(np.exp(rng.uniform(np.log(self.n_min), np.log(self.n_max + 1))))
        n = min(max(n, self.n_min), self.n_max)
        m = max(2, int(round(n * rng.uniform(1.0 - self.aspect_jitter, 1.0))))
        n1, n2 = (n, m) if rng.random() < 0.5 else (m, n)
        frac = float(rng.uniform(*self.collision_fraction))
        return reallike_matrix(rng, n1, n2, collision_fraction=frac)


@dataclass(frozen=True)
class MatrixDataset:
    """A fixed list of matrices, drawn uniformly (``draw``) or in order (``matrices``)."""

    matrices: tuple[np.ndarray, ...]
    origin: str = "<sequence>"

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        return self.matrices[int(rng.integers(len(self.matrices)))]

    def __len__(self) -> int:
        return len(self.matrices)


def _check_matrix(arr: np.ndarray, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim != 2 or min(arr.shape) < 2:
        raise MatrixDatasetError(f"{where}: expected a 2-D collision matrix, got shape {arr.shape}")
    if arr.dtype != np.bool_:
        if not np.issubdtype(arr.dtype, np.integer) or (arr.size and arr.max() > 1) or (
            arr.size and arr.min() < 0
        ):
            raise MatrixDatasetError(
                f"{where}: expected a bool (or 0/1 integer) matrix, got dtype {arr.dtype}"
            )
        arr = arr.astype(np.bool_)
    if arr[0, 0] or arr[-1, -1]:
        raise MatrixDatasetError(f"{where}: start or goal cell collides; no schedule exists")
    return np.ascontiguousarray(arr)


def _split_stack(arr: np.ndarray, where: str) -> list[np.ndarray]:
    if arr.ndim == 3:
        return [_check_matrix(a, f"{where}[{k}]") for k, a in enumerate(arr)]
    return [_check_matrix(arr, where)]


def load_matrix_dataset(source: str | os.PathLike | Iterable[np.ndarray]) -> MatrixDataset:
    """A :class:`MatrixDataset` from a path (``.npz``, ``.npy``, folder of ``.npy``) or arrays.

    Files are untrusted: loaded without pickle. Arrays in an ``.npz`` are taken in sorted name
    order; a 3-D array is a stack of equally sized matrices.
    """
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if path.is_dir():
            files = sorted(path.glob("*.npy"))
            if not files:
                raise MatrixDatasetError(f"{path}: folder holds no .npy matrices")
            mats = [m for f in files for m in _split_stack(load_npy(f), str(f))]
        elif path.suffix == ".npz":
            arrays = load_npz(path)
            mats = [m for k in sorted(arrays) for m in _split_stack(arrays[k], f"{path}:{k}")]
        elif path.suffix == ".npy":
            mats = _split_stack(load_npy(path), str(path))
        else:
            raise MatrixDatasetError(
                f"{path}: not a matrix dataset (expected .npz, .npy or a folder of .npy)"
            )
        origin = str(path)
    else:
        try:
            items = list(source)
        except TypeError:
            raise MatrixDatasetError(
                f"matrices: expected a path or an iterable of bool arrays, got {type(source)}"
            ) from None
        mats = [m for k, a in enumerate(items) for m in _split_stack(np.asarray(a), f"[{k}]")]
        origin = "<sequence>"
    if not mats:
        raise MatrixDatasetError(f"{origin}: the dataset holds no matrices")
    return MatrixDataset(tuple(mats), origin)


def as_matrix_source(matrices: object, default: object) -> object:
    """``default`` when ``matrices`` is None, a source object as is, else a loaded dataset."""
    if matrices is None:
        return default
    if hasattr(matrices, "draw"):
        return matrices
    return load_matrix_dataset(matrices)  # type: ignore[arg-type]
