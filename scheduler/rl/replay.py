"""Uniform replay buffer (numpy ring buffer), with the expert label of every stored state.

Observations are stored as given (an array, or a dict of arrays); binary ``uint8`` grids (the
source's 40 x 40 x 2 observation holds only 0 and 1) are bit-packed, so the source's 100 000
transitions take 80 MB instead of 640 MB. Sampling draws from a ``numpy.random.Generator``, and
the whole buffer saves to and loads from an ``.npz`` for exact resumption.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robots.files import atomic_save_npz, load_npz

from .errors import PolicyFileError


class ReplayBuffer:
    """Ring buffer of ``(obs, action, reward, next_obs, done, optimal (3,))`` transitions."""

    def __init__(self, capacity: int, obs_example: object, packed: bool = False) -> None:
        self.capacity = int(capacity)
        self.packed = bool(packed)
        self.keys = sorted(obs_example) if isinstance(obs_example, dict) else None
        self._shapes: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        self.data: dict[str, np.ndarray] = {}
        for key, value in self._items(obs_example):
            arr = np.asarray(value)
            self._shapes[key] = (arr.shape, arr.dtype)
            stored = np.packbits(arr.reshape(-1)) if self.packed else arr
            for prefix in ("obs/", "next/"):
                self.data[prefix + key] = np.zeros((self.capacity,) + stored.shape, stored.dtype)
        self.data["action"] = np.zeros(self.capacity, np.int64)
        self.data["reward"] = np.zeros(self.capacity, np.float32)
        self.data["done"] = np.zeros(self.capacity, np.float32)
        self.data["optimal"] = np.zeros((self.capacity, 3), np.bool_)
        self.size = 0
        self.cursor = 0

    def _items(self, obs: object):
        if self.keys is None:
            return [("x", obs)]
        return [(k, obs[k]) for k in self.keys]  # type: ignore[index]

    def _encode(self, arr: np.ndarray) -> np.ndarray:
        return np.packbits(np.asarray(arr).reshape(-1)) if self.packed else arr

    def add(self, obs, action: int, reward: float, next_obs, done: bool,
            optimal: np.ndarray | None = None) -> None:
        c = self.cursor
        for key, arr in self._items(obs):
            self.data["obs/" + key][c] = self._encode(arr)
        for key, arr in self._items(next_obs):
            self.data["next/" + key][c] = self._encode(arr)
        self.data["action"][c] = action
        self.data["reward"][c] = reward
        self.data["done"][c] = float(done)
        self.data["optimal"][c] = False if optimal is None else optimal
        self.cursor = (c + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _decode(self, prefix: str, idx: np.ndarray):
        out = {}
        for key, (shape, dtype) in self._shapes.items():
            raw = self.data[prefix + key][idx]
            if self.packed:
                n = int(np.prod(shape))
                raw = np.unpackbits(raw, axis=1, count=n).reshape((len(idx),) + shape)
            out[key] = raw.astype(dtype, copy=False)
        return out["x"] if self.keys is None else out

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, object]:
        """A uniform batch (with replacement, like TF-Agents' uniform replay)."""
        idx = rng.integers(self.size, size=batch_size)
        return {
            "obs": self._decode("obs/", idx),
            "next_obs": self._decode("next/", idx),
            "action": self.data["action"][idx],
            "reward": self.data["reward"][idx],
            "done": self.data["done"][idx],
            "optimal": self.data["optimal"][idx],
        }

    def save(self, path: str | Path) -> None:
        arrays = {k: v[: self.size] for k, v in self.data.items()}
        arrays["_meta"] = np.array([self.size, self.cursor, self.capacity], dtype=np.int64)
        atomic_save_npz(path, {k.replace("/", "__"): v for k, v in arrays.items()})

    def load(self, path: str | Path) -> None:
        try:
            arrays = load_npz(path, required=("_meta",))
        except Exception as exc:
            raise PolicyFileError(f"{path}: replay buffer unreadable ({exc}); delete it and "
                                  "the checkpoint to restart the run") from None
        size, cursor, capacity = (int(v) for v in arrays.pop("_meta"))
        if capacity != self.capacity:
            raise PolicyFileError(
                f"{path}: replay capacity {capacity} differs from the config's {self.capacity}"
            )
        for key, value in arrays.items():
            name = key.replace("__", "/")
            if name not in self.data or value.shape[1:] != self.data[name].shape[1:]:
                raise PolicyFileError(f"{path}: replay array {name!r} does not match the config")
            self.data[name][:size] = value
        self.size, self.cursor = size, cursor


class GridReplay:
    """Replay for Q-map networks: each episode's grid stored once, transitions as cells.

    A Q-map network gives the Q-values of every cell of a grid in one pass, and a transition's
    state and next state lie on the same grid, so a batch is best read from few grids:
    :meth:`sample_grouped` draws ``batch_size / per_grid`` anchor transitions uniformly, then
    ``per_grid`` transitions uniformly among those on each anchor's grid. ``per_grid = 1`` is
    the source's uniform sampling (with replacement). Grids ``bool (P, P)`` are bit-packed; there
    are never more grids than transitions, so the grid ring (``capacity``) never drops a grid
    that a stored transition still uses.
    """

    def __init__(self, capacity: int, n_pad: int) -> None:
        self.capacity = int(capacity)
        self.n_pad = int(n_pad)
        nbytes = (self.n_pad * self.n_pad + 7) // 8
        self.data: dict[str, np.ndarray] = {
            "grid_bits": np.zeros((self.capacity, nbytes), np.uint8),
            "grid_id": np.zeros(self.capacity, np.int64),
            "pos": np.zeros((self.capacity, 2), np.int64),
            "next_pos": np.zeros((self.capacity, 2), np.int64),
            "action": np.zeros(self.capacity, np.int64),
            "reward": np.zeros(self.capacity, np.float32),
            "done": np.zeros(self.capacity, np.float32),
            "optimal": np.zeros((self.capacity, 3), np.bool_),
        }
        self.size = 0
        self.cursor = 0
        self.grid_cursor = 0
        self._last_grid: np.ndarray | None = None

    def add(self, grid: np.ndarray, pos, action: int, reward: float, next_pos, done: bool,
            optimal: np.ndarray | None = None) -> None:
        """One transition on ``grid bool (P, P)`` from cell ``pos`` to ``next_pos``."""
        grid = np.asarray(grid, dtype=np.bool_)
        d = self.data
        if self._last_grid is None or not np.array_equal(grid, self._last_grid):
            self.grid_cursor = (self.grid_cursor + 1) % self.capacity
            d["grid_bits"][self.grid_cursor] = np.packbits(grid.reshape(-1))
            self._last_grid = grid.copy()
        c = self.cursor
        d["grid_id"][c] = self.grid_cursor
        d["pos"][c] = pos
        d["next_pos"][c] = next_pos
        d["action"][c] = action
        d["reward"][c] = reward
        d["done"][c] = float(done)
        d["optimal"][c] = False if optimal is None else optimal
        self.cursor = (c + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _grids(self, ids: np.ndarray) -> np.ndarray:
        n = self.n_pad * self.n_pad
        bits = np.unpackbits(self.data["grid_bits"][ids], axis=1, count=n)
        return bits.reshape(len(ids), self.n_pad, self.n_pad).astype(np.bool_)

    def sample_grouped(self, rng: np.random.Generator, batch_size: int,
                       per_grid: int) -> dict[str, np.ndarray]:
        """``grids bool (G, P, P)``, ``group int64 (B,)`` and the transitions' fields."""
        per_grid = max(1, min(int(per_grid), batch_size))
        n_groups = max(1, batch_size // per_grid)
        gid = self.data["grid_id"][: self.size]
        anchors = rng.integers(self.size, size=n_groups)
        if per_grid == 1:
            idx = anchors
            groups, group = np.unique(gid[idx], return_inverse=True)
        else:
            groups = gid[anchors]
            parts = []
            for g in groups:
                cand = np.flatnonzero(gid == g)
                parts.append(cand[rng.integers(len(cand), size=per_grid)])
            idx = np.concatenate(parts)
            group = np.repeat(np.arange(n_groups), per_grid)
        d = self.data
        return {
            "grids": self._grids(groups), "group": group.astype(np.int64),
            "pos": d["pos"][idx], "next_pos": d["next_pos"][idx], "action": d["action"][idx],
            "reward": d["reward"][idx], "done": d["done"][idx], "optimal": d["optimal"][idx],
        }

    def save(self, path: str | Path) -> None:
        arrays = {k: v for k, v in self.data.items()}
        arrays["_meta"] = np.array([self.size, self.cursor, self.capacity, self.grid_cursor],
                                   dtype=np.int64)
        atomic_save_npz(path, arrays)

    def load(self, path: str | Path) -> None:
        try:
            arrays = load_npz(path, required=("_meta", *self.data))
        except Exception as exc:
            raise PolicyFileError(f"{path}: replay buffer unreadable ({exc}); delete it and "
                                  "the checkpoint to restart the run") from None
        size, cursor, capacity, grid_cursor = (int(v) for v in arrays.pop("_meta"))
        if capacity != self.capacity:
            raise PolicyFileError(
                f"{path}: replay capacity {capacity} differs from the config's {self.capacity}"
            )
        for key, value in arrays.items():
            if key not in self.data or value.shape != self.data[key].shape:
                raise PolicyFileError(f"{path}: replay array {key!r} does not match the config")
            self.data[key][:] = value
        self.size, self.cursor, self.grid_cursor = size, cursor, grid_cursor
        self._last_grid = self._grids(np.array([grid_cursor]))[0] if size else None
