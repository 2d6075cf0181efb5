"""Resumable tiles: each finished tile is one atomic file in a checkpoint folder.

Layout: ``header.json`` (format, sha256 digest of the inputs, matrix shape, tile size) and
``tile_{index:06d}.npz`` per finished tile (bit-packed cells, the digest, the tile's place and
a sha256 of its bits). A folder made for other inputs, or a tile file that does not verify,
raises :class:`CheckpointError` naming the file and what to do; nothing is silently reused.
``restart=True`` forgets every finished tile of the folder and starts over.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from robots.files import atomic_save_npz, atomic_write_json

from .errors import CheckpointError
from .tiles import Tile

FORMAT = "fibresim-collision-tiles/1"


class TileCheckpoint:
    """Finished tiles of one pair problem under ``folder``."""

    def __init__(self, folder: str | Path, digest: str, shape: tuple[int, int], tile: int,
                 restart: bool = False):
        self.folder = Path(folder)
        self.digest = digest
        self.header = {"format": FORMAT, "digest": digest, "shape": list(map(int, shape)),
                       "tile": int(tile)}
        header_path = self.folder / "header.json"
        if restart:  # recompute everything: forget the finished tiles
            for f in self.folder.glob("tile_*.npz"):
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
            return
        atomic_write_json(header_path, self.header)

    def path(self, index: int) -> Path:
        return self.folder / f"tile_{index:06d}.npz"

    def save(self, tile: Tile, packed: np.ndarray) -> None:
        """Store a finished tile atomically. Without an fsync: thousands of tiles of a whole
        ply would wait on the disk for over a minute, and a tile truncated by a power loss
        fails its checksum on load (refused by name, never reused)."""
        atomic_save_npz(self.path(tile.index), {
            "bits": packed,
            "place": np.asarray(tile, dtype=np.int64),
            "digest": np.frombuffer(bytes.fromhex(self.digest), dtype=np.uint8),
            "sha256": np.frombuffer(hashlib.sha256(packed.tobytes()).digest(), dtype=np.uint8),
        }, durable=False)

    def load(self, tile: Tile) -> np.ndarray | None:
        """The packed bits of a finished tile, None if not done yet; CheckpointError if the
        file is corrupt or belongs to other inputs."""
        path = self.path(tile.index)
        if not path.exists():
            return None
        hint = "delete this file to recompute the tile"
        if path.is_symlink():
            raise CheckpointError(f"{path}: is a symbolic link, not a tile this run wrote; "
                                  f"{hint}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in ("bits", "place", "digest", "sha256")}
        except Exception as exc:  # zip, npy and key errors all mean the same to the user
            raise CheckpointError(f"{path}: corrupt tile checkpoint ({type(exc).__name__}: "
                                  f"{exc}); {hint}") from None
        bits = arrays["bits"]
        n = tile.shape[0] * tile.shape[1]
        if arrays["digest"].tobytes().hex() != self.digest:
            raise CheckpointError(f"{path}: tile belongs to other inputs; {hint}")
        if (arrays["place"].tolist() != list(tile) or bits.dtype != np.uint8
                or bits.shape != ((n + 7) // 8,)):
            raise CheckpointError(f"{path}: tile has the wrong place or size; {hint}")
        if hashlib.sha256(bits.tobytes()).digest() != arrays["sha256"].tobytes():
            raise CheckpointError(f"{path}: tile bits fail their checksum; {hint}")
        return bits
