"""Safe file handling shared by every stage: atomic writes, checksums, untrusted loads.

Lives at the root of the data flow (``robots`` imports nothing of ours) so that jobs, sim and
scheduler all write files the same way. Rules: a file appears complete or not at all
(write to a temporary sibling, fsync, rename); files handed to us are untrusted (no pickle,
no paths escaping the run directory).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputFileError


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write JSON (sorted keys, indented, trailing newline) atomically: byte-stable output."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_save_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Save one array as ``.npy`` atomically."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    return atomic_write_bytes(path, buf.getvalue())


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Arrays as compressed ``.npz`` bytes, bit-reproducibly.

    ``np.savez_compressed`` stamps the current time into the zip entries; we write the zip
    ourselves with a fixed timestamp and sorted names so the same arrays give the same bytes.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            entry = io.BytesIO()
            np.save(entry, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, entry.getvalue())
    return buf.getvalue()


def atomic_save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """Save arrays as a compressed ``.npz`` atomically and bit-reproducibly (:func:`npz_bytes`)."""
    return atomic_write_bytes(path, npz_bytes(arrays))


def load_npz(path: str | os.PathLike, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Load an untrusted ``.npz`` (no pickle) into a dict; clear error if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputFileError(f"{path}: not a readable .npz file ({exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputFileError(f"{path}: missing array(s) {missing}; found {sorted(arrays)}")
    return arrays


def load_npy(path: str | os.PathLike) -> np.ndarray:
    """Load an untrusted ``.npy`` (no pickle); clear error if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: file not found")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputFileError(f"{path}: not a readable .npy file ({exc})") from None


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def safe_join(root: str | os.PathLike, relative: str | os.PathLike) -> Path:
    """``root / relative``, refusing paths that escape ``root`` (absolute, ``..``, symlinks)."""
    root_resolved = Path(root).resolve()
    candidate = (root_resolved / relative).resolve()
    if candidate != root_resolved and root_resolved not in candidate.parents:
        raise InputFileError(f"{relative}: path escapes the run directory {root_resolved}")
    return candidate


def package_versions(names: tuple[str, ...] = (
    "numpy", "numba", "pybullet", "python-fcl", "yourdfpy", "trimesh", "example-robot-data",
    "ruckig", "rerun-sdk", "torch", "gymnasium", "ray", "fibresim",
)) -> dict[str, str]:
    """Installed versions of the packages that shape our outputs (for manifests)."""
    from importlib import metadata

    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
