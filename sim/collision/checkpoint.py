"""Resumable tiles: finished tiles are kept in a checkpoint folder, a batch per atomic file.

Layout: ``header.json`` (format, sha256 digest of the inputs, matrix shape, tile size) and
``batch_{k:06d}.npz`` files, each holding the tiles finished since the previous batch: their
places ``place (N, 5) int64`` (tile index, i0, i1, j0, j1), their bit-packed cells one after
the other ``bits`` with ``sizes (N,)`` bytes each, the inputs' digest and a sha256 of
``bits``. A batch is written every :data:`FLUSH_TILES` tiles or :data:`FLUSH_S` seconds,
whichever comes first, and whatever is left when the computation ends or is interrupted
(an exception); a killed process loses at most the tiles of the last few seconds. (One
file per tile, the first layout, cost ~1.1 ms of the parent per tile: 22 s over a whole
part's 20 000 tiles; such ``tile_{index:06d}.npz`` files are still read.)

A folder made for other inputs, or a file that does not verify, raises
:class:`CheckpointError` naming the file and what to do; nothing is silently reused.
``restart=True`` forgets every finished tile of the folder and starts over.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from robots.files import atomic_save_npz, atomic_write_json

from .errors import CheckpointError
from .tiles import Tile

FORMAT = "fibresim-collision-tiles/1"
FLUSH_TILES = 1024
FLUSH_S = 5.0
_KEYS = ("bits", "sizes", "place", "digest", "sha256")


class TileCheckpoint:
    """Finished tiles of one pair problem under ``folder``: :meth:`finished` reads them,
    :meth:`save` buffers a new one, :meth:`flush` writes the buffer as one batch file."""

    def __init__(self, folder: str | Path, digest: str, shape: tuple[int, int], tile: int,
                 restart: bool = False):
        self.folder = Path(folder)
        self.digest = digest
        self.header = {"format": FORMAT, "digest": digest, "shape": list(map(int, shape)),
                       "tile": int(tile)}
        self._buffer: list[tuple[Tile, np.ndarray]] = []
        self._last_flush = time.monotonic()
        header_path = self.folder / "header.json"
        if restart:  # recompute everything: forget the finished tiles
            for f in (*self.folder.glob("tile_*.npz"), *self.folder.glob("batch_*.npz")):
                f.unlink()
        elif header_path.exists():
            try:
                old = json.loads(header_path.read_text())
            except (OSError, ValueError) as exc:
                raise CheckpointError(
                    f"{header_path}: unreadable checkpoint header ({exc}); delete the folder "
                    "to recompute (restart=True from Python)") from None
            if old != self.header:
                what = ("other inputs (geometry, poses or clearance changed)"
                        if old.get("digest") != digest else "another tile size or shape")
                raise CheckpointError(f"{self.folder}: checkpoint belongs to {what}; delete "
                                      "the folder to recompute (restart=True from Python)")
            self._next = 1 + max((int(p.stem[6:]) for p in self.folder.glob("batch_*.npz")
                                  if p.stem[6:].isdigit()), default=-1)
            return
        self._next = 0
        atomic_write_json(header_path, self.header)

    def batch_path(self, k: int) -> Path:
        return self.folder / f"batch_{k:06d}.npz"

    def save(self, tile: Tile, packed: np.ndarray) -> None:
        """Keep a finished tile; the buffer is written (:meth:`flush`) once it holds
        :data:`FLUSH_TILES` tiles or the last batch is :data:`FLUSH_S` seconds old."""
        self._buffer.append((tile, packed))
        if len(self._buffer) >= FLUSH_TILES or time.monotonic() - self._last_flush >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the buffered tiles as one batch file, atomically. Without an fsync: a
        batch truncated by a power loss fails its checksum on load (refused by name, never
        reused)."""
        self._last_flush = time.monotonic()
        if not self._buffer:
            return
        bits = np.concatenate([b for _, b in self._buffer]).astype(np.uint8, copy=False)
        atomic_save_npz(self.batch_path(self._next), {
            "bits": bits,
            "sizes": np.asarray([b.size for _, b in self._buffer], dtype=np.int64),
            "place": np.asarray([tuple(t) for t, _ in self._buffer], dtype=np.int64),
            "digest": np.frombuffer(bytes.fromhex(self.digest), dtype=np.uint8),
            "sha256": np.frombuffer(hashlib.sha256(bits.tobytes()).digest(), dtype=np.uint8),
        }, durable=False)
        self._next += 1
        self._buffer.clear()

    def finished(self, tiles: list[Tile]) -> dict[int, np.ndarray]:
        """``{tile index: packed bits}`` of the finished tiles among ``tiles`` (the grid's
        tiles to compute); CheckpointError if a file is corrupt, belongs to other inputs or
        holds a tile of another place or size."""
        by_index = {t.index: t for t in tiles}
        out: dict[int, np.ndarray] = {}
        for path in sorted(self.folder.glob("batch_*.npz")):
            arrays = self._read(path, _KEYS)
            place, sizes, bits = arrays["place"], arrays["sizes"], arrays["bits"]
            hint = "delete this file to recompute its tiles"
            if (place.ndim != 2 or place.shape[1] != 5 or sizes.shape != (len(place),)
                    or bits.dtype != np.uint8 or bits.ndim != 1 or sizes.min(initial=0) < 0
                    or int(sizes.sum()) != bits.size):
                raise CheckpointError(f"{path}: batch of the wrong layout; {hint}")
            if hashlib.sha256(bits.tobytes()).digest() != arrays["sha256"].tobytes():
                raise CheckpointError(f"{path}: tile bits fail their checksum; {hint}")
            offsets = np.concatenate([[0], np.cumsum(sizes)])
            for k, row in enumerate(place.tolist()):
                t = by_index.get(row[0])
                if t is None:
                    continue  # a tile the caller no longer asks for (e.g. now skipped)
                n = t.shape[0] * t.shape[1]
                if row != list(t) or int(sizes[k]) != (n + 7) // 8:
                    raise CheckpointError(f"{path}: tile {row[0]} has the wrong place or "
                                          f"size; {hint}")
                out[t.index] = bits[offsets[k]:offsets[k + 1]]
        for path in self.folder.glob("tile_*.npz"):  # the first layout, one tile per file
            index = path.stem[5:]
            t = by_index.get(int(index)) if index.isdigit() else None
            if t is None or t.index in out:
                continue
            out[t.index] = self._legacy_tile(path, t)
        return out

    def _read(self, path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        hint = "delete this file to recompute its tiles"
        if path.is_symlink():
            raise CheckpointError(f"{path}: is a symbolic link, not a file this run wrote; "
                                  f"{hint}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in keys}
        except Exception as exc:  # zip, npy and key errors all mean the same to the user
            raise CheckpointError(f"{path}: corrupt tile checkpoint ({type(exc).__name__}: "
                                  f"{exc}); {hint}") from None
        if arrays["digest"].tobytes().hex() != self.digest:
            raise CheckpointError(f"{path}: tiles belong to other inputs; {hint}")
        return arrays

    def _legacy_tile(self, path: Path, tile: Tile) -> np.ndarray:
        arrays = self._read(path, ("bits", "place", "digest", "sha256"))
        bits = arrays["bits"]
        n = tile.shape[0] * tile.shape[1]
        hint = "delete this file to recompute the tile"
        if (arrays["place"].tolist() != list(tile) or bits.dtype != np.uint8
                or bits.shape != ((n + 7) // 8,)):
            raise CheckpointError(f"{path}: tile has the wrong place or size; {hint}")
        if hashlib.sha256(bits.tobytes()).digest() != arrays["sha256"].tobytes():
            raise CheckpointError(f"{path}: tile bits fail their checksum; {hint}")
        return bits
