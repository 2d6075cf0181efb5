"""Safe file handling shared by every stage: atomic writes, checksums, untrusted loads.

Lives at the root of the data flow (``robots`` imports nothing of ours) so that jobs, sim and
scheduler all write files the same way. Rules: a file appears complete or not at all
(write to a temporary sibling, fsync, rename); files handed to us are untrusted (no pickle,
no paths escaping the run directory).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
import threading
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FibreSimError, InputFileError

# The largest array an untrusted .npy / .npz member may declare before we allocate it [bytes];
# FIBRESIM_MAX_ARRAY_BYTES raises it for a machine that has the memory.
DEFAULT_MAX_ARRAY_BYTES = 4 << 30
_UMASK_LOCK = threading.Lock()


def max_array_bytes() -> int:
    """The size limit for untrusted arrays (``FIBRESIM_MAX_ARRAY_BYTES``, default 4 GiB)."""
    raw = os.environ.get("FIBRESIM_MAX_ARRAY_BYTES")
    try:
        return int(raw) if raw else DEFAULT_MAX_ARRAY_BYTES
    except ValueError:
        return DEFAULT_MAX_ARRAY_BYTES


def current_umask() -> int:
    """The process umask (read without changing it where /proc allows)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def file_mode() -> int:
    """Permission bits of a new regular file under the current umask (``0o666 & ~umask``)."""
    return 0o666 & ~current_umask()


def atomic_write_bytes(path: str | os.PathLike, data: bytes, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename).

    The file gets the permissions of an ordinary new file under the umask (``mkstemp`` alone
    would leave it 0600). ``durable=False`` skips the fsync (milliseconds per file): the
    rename still makes the file whole or absent after a killed process, only a power loss
    may leave it truncated, so use it only for files whose reader verifies a checksum (tile
    checkpoints)."""
    return _atomic_write(path, lambda f: f.write(data), durable)


def _atomic_write(path: str | os.PathLike, write, durable: bool = True) -> Path:
    """:func:`atomic_write_bytes` with the bytes written by ``write(file)``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            if durable:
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
    """Save one array as ``.npy`` atomically (streamed into the temporary file: no copy of
    the whole file in memory, 1.4 GB for a whole ply's pair matrix)."""
    return _atomic_write(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))


def npz_bytes(arrays: Mapping[str, np.ndarray], compress: bool = True) -> bytes:
    """Arrays as compressed ``.npz`` bytes, bit-reproducibly.

    ``np.savez_compressed`` stamps the current time into the zip entries; we write the zip
    ourselves with a fixed timestamp and sorted names so the same arrays give the same bytes.
    ``compress=False`` stores the entries as they are (``np.savez``; for float data that
    deflate barely shrinks and that is written often, e.g. 4 ms trajectories).
    """
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for name in sorted(arrays):
            entry = io.BytesIO()
            np.save(entry, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            info.external_attr = 0o644 << 16
            zf.writestr(info, entry.getvalue())
    return buf.getvalue()


def atomic_save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray],
                    durable: bool = True, compress: bool = True) -> Path:
    """Save arrays as a compressed ``.npz`` atomically and bit-reproducibly (:func:`npz_bytes`;
    ``durable`` as in :func:`atomic_write_bytes`; ``compress=False``: stored, not deflated)."""
    return atomic_write_bytes(path, npz_bytes(arrays, compress), durable)


def _read_npy_header(f, where: str) -> tuple[tuple[int, ...], np.dtype, int]:
    """``(shape, dtype, data bytes)`` declared by the ``.npy`` header at ``f``'s position."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = fmt.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = fmt.read_array_header_2_0(f)
        else:
            shape, _, dtype = fmt._read_array_header(f, version)  # noqa: SLF001 - v3 header
    except (ValueError, EOFError, OSError, SyntaxError, TypeError) as exc:
        raise InputFileError(f"{where}: not a readable .npy header ({exc})") from None
    if dtype.hasobject:
        raise InputFileError(f"{where}: object arrays (pickle) are not accepted")
    count = 1
    for n in shape:
        count *= int(n)
    return tuple(int(n) for n in shape), dtype, count * dtype.itemsize


def _check_declared_size(where: str, shape, dtype, nbytes: int, limit: int | None) -> None:
    limit = max_array_bytes() if limit is None else limit
    if nbytes > limit:
        raise InputFileError(
            f"{where}: declares a {dtype} array of shape {shape} ({nbytes / 2**30:.2f} GiB), "
            f"over the limit of {limit / 2**30:.2f} GiB; refused before reading (set "
            "FIBRESIM_MAX_ARRAY_BYTES to raise the limit)")


def check_npy_file(path: str | os.PathLike, max_bytes: int | None = None
                   ) -> tuple[tuple[int, ...], np.dtype]:
    """Check an untrusted ``.npy`` before reading it: header readable, no objects, declared
    size within the limit and backed by the file (not truncated). Returns (shape, dtype)."""
    path = Path(path)
    with open(path, "rb") as f:
        shape, dtype, nbytes = _read_npy_header(f, str(path))
        data_start = f.tell()
    _check_declared_size(str(path), shape, dtype, nbytes, max_bytes)
    size = path.stat().st_size
    if size < data_start + nbytes:
        raise InputFileError(f"{path}: truncated: the header declares {dtype} {shape} "
                             f"({nbytes} bytes) but only {size - data_start} follow it")
    return shape, dtype


def check_npz_file(path: str | os.PathLike, max_bytes: int | None = None) -> None:
    """Check every member of an untrusted ``.npz`` like :func:`check_npy_file` (declared sizes
    from the members' headers, summed against the limit) before decompressing any data."""
    path = Path(path)
    limit = max_array_bytes() if max_bytes is None else max_bytes
    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                where = f"{path}: member {info.filename!r}"
                with zf.open(info) as member:
                    shape, dtype, nbytes = _read_npy_header(member, where)
                _check_declared_size(where, shape, dtype, nbytes, limit)
                total += nbytes
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError,
            NotImplementedError) as exc:
        raise InputFileError(f"{path}: not a readable .npz file ({exc})") from None
    _check_declared_size(str(path), "(all members)", "mixed", total, limit)


def load_npz(path: str | os.PathLike, required: tuple[str, ...] = (),
             max_bytes: int | None = None) -> dict[str, np.ndarray]:
    """Load an untrusted ``.npz`` (no pickle, sizes checked first) into a dict; clear error if
    missing, corrupt or too large."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: file not found")
    check_npz_file(path, max_bytes)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, MemoryError) as exc:
        raise InputFileError(f"{path}: not a readable .npz file ({exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputFileError(f"{path}: missing array(s) {missing}; found {sorted(arrays)}")
    return arrays


def load_npy(path: str | os.PathLike, max_bytes: int | None = None) -> np.ndarray:
    """Load an untrusted ``.npy`` (no pickle); its header is checked first (declared size
    within ``max_bytes``, data present), so a lying or huge file is refused before any
    allocation; clear error if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: file not found")
    check_npy_file(path, max_bytes)
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, MemoryError) as exc:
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


def refuse_symlinks(root: str | os.PathLike, relative: str | os.PathLike) -> Path:
    """``root / relative`` when neither it nor a folder between it and ``root`` is a symlink
    (a reused artefact must be the file the run wrote, not a link to another); else
    :class:`InputFileError`."""
    root = Path(root)
    path = root
    for part in Path(relative).parts:
        path = path / part
        if path.is_symlink():
            raise InputFileError(f"{path}: is a symbolic link; a run directory's files must be "
                                 "regular files (replace the link by the file or recompute)")
    return safe_join(root, relative)


class TamperedFilesError(InputFileError):
    """Files of a run directory differ from the sha256 recorded in its manifest."""


def verify_files_sha256(root: str | os.PathLike, files_sha256: Mapping[str, str],
                        only: tuple[str, ...] | None = None) -> None:
    """Check a run directory's files against the manifest's ``files_sha256``.

    ``only``: the relative paths to check (default every recorded file that is present).
    Raises :class:`TamperedFilesError` naming every file whose bytes differ, that became a
    symlink, or whose recorded path escapes ``root``; files absent from the record are not
    checked (a reader reports missing files itself)."""
    root = Path(root)
    if not isinstance(files_sha256, Mapping):
        raise InputFileError(f"{root}/manifest.json: files_sha256 must be an object")
    bad = []
    for rel, digest in sorted(files_sha256.items()):
        if only is not None and rel not in only:
            continue
        if not isinstance(rel, str) or not isinstance(digest, str):
            raise InputFileError(f"{root}/manifest.json: files_sha256 entry {rel!r} is not a "
                                 "path -> hex digest pair")
        try:
            path = refuse_symlinks(root, rel)
        except InputFileError:
            bad.append(rel)
            continue
        if path.is_file() and sha256_file(path) != digest:
            bad.append(rel)
    if bad:
        raise TamperedFilesError(
            f"{root}: {len(bad)} file(s) differ from the sha256 in manifest.json: "
            f"{', '.join(bad)}; they were changed after the run was written; regenerate the "
            "run (`sim generate` into a fresh --out) or restore the files")


def verify_run_dir(run_dir: str | os.PathLike,
                   skip_prefixes: tuple[str, ...] = ("recordings/",)) -> None:
    """Verify a run directory's files against its ``manifest.json`` ``files_sha256`` (the
    call every run-directory reader makes before using the files).

    A missing manifest or a manifest without ``files_sha256`` verifies nothing (the reader
    reports what it lacks); ``skip_prefixes``: outputs that later commands rewrite (a new
    recording). Raises :class:`TamperedFilesError` naming every changed file."""
    root = Path(run_dir)
    manifest = root / "manifest.json"
    if manifest.is_symlink():
        raise InputFileError(f"{manifest}: is a symbolic link; refused")
    if not manifest.is_file():
        return
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputFileError(f"{manifest}: not valid JSON ({exc})") from None
    files = data.get("files_sha256") if isinstance(data, dict) else None
    if files is None:
        return
    if not isinstance(files, Mapping):
        raise InputFileError(f"{manifest}: files_sha256 must be an object")
    verify_files_sha256(root, {k: v for k, v in files.items()
                               if not str(k).startswith(skip_prefixes)})


class RunDirBusyError(FibreSimError):
    """Another process holds the run directory's lock."""


@contextlib.contextmanager
def run_dir_lock(run_dir: str | os.PathLike, what: str = "sim"):
    """Hold an exclusive, non-blocking lock on ``run_dir/.lock`` for the block.

    A second writer into the same run directory is refused at once with
    :class:`RunDirBusyError` naming the holder's pid (the lock is released by the kernel
    when its holder exits, even by SIGKILL, so no stale lock can remain)."""
    import fcntl

    run_dir = Path(run_dir)
    lock_path = run_dir / ".lock"
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, file_mode())
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            raise RunDirBusyError(
                f"{run_dir}: another process (pid {holder}) is writing this run directory; "
                "wait for it to finish, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {what}\n".encode(), 0)
        yield lock_path
    finally:
        os.close(fd)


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
