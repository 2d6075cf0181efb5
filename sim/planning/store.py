"""Job pieces of two units and the collision blocks of their pairs, computed once and stored.

A :class:`PieceStore` holds, for the two units of one rail group, every job piece (one per
course within reach), the transit and park pieces an order has asked for (planned on first
use), and the collision block of every pair of pieces of the two units that has been needed:
``block[i, j]`` = unit a at row i of its piece and unit b at row j of its piece are closer
than the clearance. Blocks come from the exact fast method of :mod:`sim.collision` (one
:class:`~sim.collision.tiles.PairProblem` over the concatenated pieces, one tile per piece
pair, so any executor gives the same bits). A pair whose swept volumes never come within the
clearance (the axis-aligned boxes of every link's oriented box over all steps of both
pieces are farther apart than the clearance) stores nothing: it is free.

Keys: ``j{job}`` job in the course's own direction, ``j{job}r`` reversed, either with ``u`` /
``d`` appended for the tool roll one turn up / down; with ``a``, ``b`` such job tokens
(``12``, ``12r``, ``12ru``): ``s{a}`` start into job a (``start = home`` only),
``t{a}-{b}`` transit from job a to job b, ``p{a}`` park after job a. :meth:`PieceStore.job_keys`
chooses each job's direction in an order as :func:`jobs.plan_unit` does.
On disk (``planning/`` in a run directory): ``pieces_u{k}.npz`` (``{key}.q``,
``{key}.T_world_tcp``, ``{key}.phase``, ``{key}.clean``), ``blocks.npz`` (bit-packed rows,
``np.packbits(axis=1)``, one array per stored block) and ``store.json`` (keys, shapes, free
pairs, unreachable jobs, cell counts, a digest of what determines the bits).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.errors import ConfigError, InputFileError
from robots.files import atomic_save_npz, atomic_write_json, load_npz

AABB_EPS_M = 1e-7


TURNS = {0: "", 1: "u", -1: "d"}  # tool roll shifted by 2 pi x turn (the same poses)


def job_key(job: int, reverse: bool = False, turn: int = 0) -> str:
    """``j{job}`` (the course in its own direction), ``j{job}r`` (reversed), with ``u`` / ``d``
    appended when the tool roll runs one turn up / down (the same poses, another joint
    path into and out of the job)."""
    return f"j{int(job)}{'r' if reverse else ''}{TURNS[turn]}"


def transit_key(a: str, b: str) -> str:
    """The transit from job piece ``a`` to job piece ``b`` (job keys): ``t{a}-{b}``."""
    return f"t{a[1:]}-{b[1:]}"


def start_key(a: str) -> str:
    """The start piece into job piece ``a`` (a job key)."""
    return f"s{a[1:]}"


def park_key(a: str) -> str:
    """The park piece after job piece ``a`` (a job key)."""
    return f"p{a[1:]}"


def key_job(token: str) -> int:
    """The job id of a job token (``12``, ``12r``, ``12ru``, ...)."""
    return int(token.rstrip("rud"))


def key_way(token: str) -> tuple[bool, int]:
    """``(reverse, turn)`` of a job token."""
    turn = 1 if token.endswith("u") else (-1 if token.endswith("d") else 0)
    return token.rstrip("ud").endswith("r"), turn


def junction_within_limits(unit, cfg, q_a: np.ndarray, q_b: np.ndarray) -> bool:
    """Whether the finite differences :func:`jobs.validate_program` checks (velocity,
    acceleration, jerk) stay within ``unit``'s limits across the junction of the joint path
    ``q_a (N, 7)`` followed by ``q_b (M, 7)`` (``q_b[0]`` is ``q_a[-1]``, kept once)."""
    from jobs.timing import DT_S

    q = np.concatenate([q_a[-4:], q_b[1:4]])
    limits = (unit.vel_limit * (1 + 1e-6), unit.acc_limit * (1 + 1e-3),
              unit.acc_limit * cfg.jerk_per_acc * (1 + 1e-3))
    return all(bool((np.abs(np.diff(q, n, axis=0)) / DT_S**n <= lim).all())
               for n, lim in zip((1, 2, 3), limits, strict=True))


@dataclass
class StoreStats:
    """Counters of the block computations (cells are piece-pair matrix cells)."""

    pairs_checked: int = 0
    pairs_free_aabb: int = 0
    pairs_same_course: int = 0
    cells_checked: int = 0
    cells_free_aabb: int = 0
    seconds: float = 0.0

    def to_json(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in vars(self).items()}


class PieceStore:
    """Pieces and piece-pair collision blocks of the two units of one rail group.

    ``cell_model``, ``tasks`` (:class:`jobs.pieces.CourseTasks` with two units), the job
    config ``cfg`` and ``clearance_m``; ``executor`` / ``workers`` as in
    :func:`sim.collision.collision_matrix` for the large batches (small ones run in this
    process).
    """

    def __init__(self, cell_model, tasks, cfg, clearance_m: float, executor: str = "local",
                 workers: int | None = 2, progress: bool = True):
        from jobs.obstacles import collision_bodies
        from sim.collision import prepare_links

        if len(tasks.unit_indices) != 2:
            raise ConfigError(f"job-level planning handles two units on one rail, this rail "
                              f"group has {len(tasks.unit_indices)}")
        self.cell_model = cell_model
        self.tasks = tasks
        self.cfg = cfg
        self.clearance_m = float(clearance_m)
        self.executor = executor
        self.workers = workers
        self.progress = progress
        self.units = [cell_model.units[i] for i in tasks.unit_indices]
        self.links = [prepare_links(u.collision_links, u.name) for u in self.units]
        self.bodies = collision_bodies(cell_model, tasks.part)
        self.courses = dict(tasks.courses)
        self.pieces: list[dict[str, object]] = [{}, {}]
        self.unreachable: list[set[str]] = [set(), set()]  # job piece keys out of reach
        self._direction: dict[tuple[int, str | None, int], str] = {}
        self._touch: dict[tuple[str, str], bool] = {}
        self._junction: dict[tuple[int, str, str], bool] = {}
        self.blocks: dict[tuple[str, str], np.ndarray | None] = {}
        self._poses: list[dict[str, np.ndarray]] = [{}, {}]
        self._aabb: list[dict[str, np.ndarray]] = [{}, {}]
        self._culled: dict[tuple[str, str], bool] = {}
        # planned transit steps of (unit, job key a, job key b), -1 where the planned
        # transit is unclean or a junction leaves the joint limits (sim.planning.costs)
        self.transit_steps: dict[tuple[int, str, str], int] = {}
        # lower bounds of the transits not planned (their direct move touches)
        self.transit_lb: dict[tuple[int, str, str], int] = {}
        self.stats = StoreStats()

    # ---------------------------------------------------------------- pieces
    def digest(self) -> str:
        """sha256 of what determines the pieces and blocks (geometry, config, clearance)."""
        from jobs.pieces import PIECES_VERSION

        h = hashlib.sha256(f"pieces/{PIECES_VERSION}".encode())
        for links in self.links:
            h.update(hashlib.sha256(links.fingerprint()).digest())
        from jobs.config import PLANNING_FIELDS

        # the search's options change no piece or block
        cfg = {k: v for k, v in self.cfg.to_dict().items() if k not in PLANNING_FIELDS}
        h.update(json.dumps(cfg, sort_keys=True).encode())
        h.update(repr(self.clearance_m).encode())
        for job, course in self.tasks.courses:
            h.update(f"{job}:{course.ply_index}:{course.index}".encode())
            h.update(np.ascontiguousarray(course.p).tobytes())
        return h.hexdigest()

    @property
    def with_start(self) -> bool:
        """Whether programs begin with a start piece (``start = home``); else at the first
        job's approach start (``first_course``, as :func:`jobs.plan_unit`)."""
        return self.cfg.start == "home"

    def reachable(self, k: int, job: int) -> bool:
        """Whether unit k (0 or 1) can lay ``job`` in either direction (plans its job pieces
        on first use)."""
        return any(self.job_piece(k, job, r) is not None for r in (False, True))

    def job_piece(self, k: int, job: int, reverse: bool = False, turn: int = 0):
        """Job piece of unit k in one direction (and tool-roll turn), or None when that is
        out of its reach (or the turned roll out of its joint range)."""
        from jobs import UnreachableCourseError
        from jobs.pieces import job_piece

        key = job_key(job, reverse, turn)
        if key in self.pieces[k]:
            return self.pieces[k][key]
        if key in self.unreachable[k]:
            return None
        if turn:
            base = self.job_piece(k, job, reverse)
            unit = self.units[k]
            q = None if base is None else base.q.copy()
            if q is not None:
                q[:, -1] += 2 * np.pi * turn
            if q is None or q[:, -1].min() < unit.lower[-1] or q[:, -1].max() > unit.upper[-1]:
                self.unreachable[k].add(key)
                return None
            piece = dataclasses.replace(base, q=q)
        else:
            try:
                piece = job_piece(self.units[k], self.courses[job], job, self.cfg, self.bodies,
                                  self.tasks.rail_windows[k], reverse)
            except UnreachableCourseError:
                self.unreachable[k].add(key)
                return None
        self.pieces[k][key] = piece
        return piece

    def job_keys(self, k: int, order, from_home: bool = False) -> list[str]:
        """The job piece keys of unit k's ``order``, each course in the direction and tool
        roll :func:`jobs.plan_unit` would take: the first one laid from the course end
        nearest the unit's home tool point (``from_home``: as the next ones), each next one
        with the quickest direct (Ruckig) transit from where the last ended that is free of
        the cell, the part and the unit itself (the quickest of all when none is)."""
        keys: list[str] = []
        for job in order:
            prev = keys[-1] if keys else ("home" if from_home else None)
            memo = (k, prev, int(job))
            if memo not in self._direction:
                self._direction[memo] = self._choose(k, prev, int(job))
            keys.append(self._direction[memo])
        return keys

    def _home_q(self, k: int) -> np.ndarray:
        q = self.units[k].home_q.copy()
        q[0] = float(np.clip(q[0], *self.tasks.rail_windows[k]))
        return q

    def _choose(self, k: int, prev: str | None, job: int) -> str:
        from jobs.motion import ruckig_transit
        from jobs.obstacles import transit_collides
        from robots.kinematics import fk_tcp

        unit = self.units[k]
        if prev is None:  # the program starts at this job: no transit, no turn
            options = [job_key(job, r) for r in (False, True)
                       if self.job_piece(k, job, r) is not None]
            if not options:
                raise ConfigError(f"unit {unit.name!r} cannot reach job {job}")
            home = fk_tcp(unit, self._home_q(k))[:3, 3]
            course = self.courses[job]
            cost = [float(np.linalg.norm((course.p[-1] if key_way(o[1:])[0] else course.p[0])
                                         - home)) for o in options]
            return options[int(np.argmin(cost))]
        options = [job_key(job, r, t) for r in (False, True) for t in (0, 1, -1)
                   if self.job_piece(k, job, r, t) is not None]
        if not options:
            raise ConfigError(f"unit {unit.name!r} cannot reach job {job}")
        q_end = self._home_q(k) if prev == "home" else self.piece(k, prev).q[-1]
        moves = [ruckig_transit(unit, q_end, self.pieces[k][o].q[0], self.cfg) for o in options]
        ranked = sorted(range(len(options)), key=lambda i: len(moves[i]))  # stable: ties keep
        for i in ranked:                                                      # the listed order
            if not transit_collides(unit, moves[i], self.cfg, self.bodies):
                return options[i]
        return options[ranked[0]]

    def junction_ok(self, k: int, key_a: str, key_b: str) -> bool:
        """Whether unit k's joints stay within their velocity, acceleration and jerk limits
        (the finite differences :func:`jobs.validate_program` checks) across the junction
        of piece ``key_a`` followed by ``key_b``: each piece is within them on its own, but
        two ramps meeting at one shared sample can add up to a little over the jerk limit."""
        memo = (k, key_a, key_b)
        if memo not in self._junction:
            self._junction[memo] = junction_within_limits(
                self.units[k], self.cfg, self.piece(k, key_a).q, self.piece(k, key_b).q)
        return self._junction[memo]

    def piece_or_none(self, k: int, key: str):
        """Job piece ``key`` of unit k, or None when that direction / turn is out of its
        reach; any other piece as :meth:`piece`."""
        if key.startswith("j"):
            return self.job_piece(k, key_job(key[1:]), *key_way(key[1:]))
        return self.piece(k, key)

    def first_poses_touch(self, key_a: str, key_b: str) -> bool:
        """Whether unit 0 at the first pose of job piece ``key_a`` and unit 1 at that of
        ``key_b`` come within the job config's clearance, at least 20 mm (FCL): the rule of
        :func:`jobs.plan_programs` for starting the later unit from home."""
        from jobs.clearance import first_poses_touch

        memo = (key_a, key_b)
        if memo not in self._touch:
            self._touch[memo] = first_poses_touch(
                self.units[0], self.piece(0, key_a).q[0], self.units[1],
                self.piece(1, key_b).q[0], max(float(self.cfg.clearance_m), 0.02))
        return self._touch[memo]

    def piece(self, k: int, key: str):
        """Piece ``key`` of unit k (transit and park pieces planned on first use)."""
        from jobs.pieces import park_piece, start_piece, transit_piece

        if key in self.pieces[k]:
            return self.pieces[k][key]
        if key.startswith("j"):
            p = self.job_piece(k, key_job(key[1:]), *key_way(key[1:]))
            if p is None:
                raise ConfigError(f"unit {self.units[k].name!r} cannot reach job piece {key}")
            return p
        if key.startswith("t"):
            a, b = key[1:].split("-")
            p = transit_piece(self.units[k], self.piece(k, "j" + a), self.piece(k, "j" + b),
                              self.cfg, self.bodies)
        elif key.startswith("s"):
            p = start_piece(self.units[k], self.piece(k, "j" + key[1:]),
                            self.tasks.rail_windows[k], self.cfg, self.bodies)
        elif key.startswith("p"):
            p = park_piece(self.units[k], self.piece(k, "j" + key[1:]),
                           self.tasks.outward[k], self.cfg, self.bodies)
        else:
            raise ConfigError(f"unknown piece key {key!r}")
        self.pieces[k][key] = p
        return p

    def poses(self, k: int, key: str) -> np.ndarray:
        """``T_world_link (T, L, 4, 4)`` of piece ``key`` of unit k."""
        from robots import fk_links

        if key not in self._poses[k]:
            self._poses[k][key] = fk_links(self.units[k], self.piece(k, key).q)
        return self._poses[k][key]

    def aabb(self, k: int, key: str) -> np.ndarray:
        """``(L, 2, 3)`` world axis-aligned box of every link's oriented box over the piece."""
        from sim.collision.geometry import obb_corners

        if key not in self._aabb[k]:
            T = self.poses(k, key)
            corners = (np.einsum("tlij,lkj->tlki", T[..., :3, :3], obb_corners(self.links[k]))
                       + T[:, :, None, :3, 3])
            self._aabb[k][key] = np.stack([corners.min(axis=(0, 2)), corners.max(axis=(0, 2))],
                                          axis=1)
        return self._aabb[k][key]

    def swept_free(self, key_a: str, key_b: str) -> bool:
        """True when no link box of piece a comes within the clearance of one of piece b."""
        A, B = self.aabb(0, key_a), self.aabb(1, key_b)
        gap = np.maximum(A[:, None, 0, :] - B[None, :, 1, :], B[None, :, 0, :] - A[:, None, 1, :])
        dist = np.sqrt((np.maximum(gap, 0.0) ** 2).sum(axis=-1))
        return bool(dist.min() > self.clearance_m + AABB_EPS_M)

    # ---------------------------------------------------------------- blocks
    def _free_without_cells(self, ka: str, kb: str) -> bool:
        """Record the pair as free when no cell needs checking (the same course, or swept
        boxes apart); counted once per pair in :attr:`stats`."""
        if (ka, kb) in self._culled:
            return self._culled[(ka, kb)]
        na, nb = self.piece(0, ka).n_steps, self.piece(1, kb).n_steps
        self.stats.pairs_checked += 1
        free = True
        if ka[0] == "j" and kb[0] == "j" and key_job(ka[1:]) == key_job(kb[1:]):
            # the same course is never laid by both units: no plan uses this pair
            self.stats.pairs_same_course += 1
        elif self.swept_free(ka, kb):
            self.stats.pairs_free_aabb += 1
            self.stats.cells_free_aabb += na * nb
        else:
            free = False
        if free:
            self.blocks[(ka, kb)] = None
        self._culled[(ka, kb)] = free
        return free

    def status(self, key_a: str, key_b: str) -> int:
        """1: the block is stored (some cell collides); 0: free (no cell collides, or the
        swept boxes prove it); -2: not computed yet. Computes no cell."""
        pair = (key_a, key_b)
        if pair not in self.blocks and not self._free_without_cells(key_a, key_b):
            return -2
        return 0 if self.blocks[pair] is None else 1

    def block(self, key_a: str, key_b: str) -> np.ndarray | None:
        """Packed block ``uint8 (n_a, ceil(n_b / 8))`` or None (free); computed if missing."""
        pair = (key_a, key_b)
        if pair not in self.blocks:
            self.ensure([pair])
        return self.blocks[pair]

    def ensure(self, pairs) -> None:
        """Compute the blocks of the ``(key_a, key_b)`` pairs not stored yet."""
        from sim.collision import BetweenStepsWarning
        from sim.collision.geometry import check_poses
        from sim.collision.matrix import _check_options
        from sim.collision.tiles import PairProblem, Tile

        todo = sorted({p for p in pairs if p not in self.blocks})
        if not todo:
            return
        t0 = time.perf_counter()
        real = [(ka, kb) for ka, kb in todo if not self._free_without_cells(ka, kb)]
        if real:
            keys_a = sorted({ka for ka, _ in real})
            keys_b = sorted({kb for _, kb in real})
            off_a = np.cumsum([0] + [self.piece(0, k).n_steps for k in keys_a])
            off_b = np.cumsum([0] + [self.piece(1, k).n_steps for k in keys_b])
            TA = np.concatenate([self.poses(0, k) for k in keys_a])
            TB = np.concatenate([self.poses(1, k) for k in keys_b])
            ia = {k: i for i, k in enumerate(keys_a)}
            ib = {k: i for i, k in enumerate(keys_b)}
            tiles = []
            for n, (ka, kb) in enumerate(real):
                tiles.append(Tile(n, int(off_a[ia[ka]]), int(off_a[ia[ka] + 1]),
                                  int(off_b[ib[kb]]), int(off_b[ib[kb] + 1])))
            _check_options(self.clearance_m, "fast", None, 512)
            problem = PairProblem(self.links[0], check_poses(TA, self.links[0].n_links, "a"),
                                  self.links[1], check_poses(TB, self.links[1].n_links, "b"),
                                  self.clearance_m, "fast")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BetweenStepsWarning)
                parallel = len(tiles) > 8 and (self.workers is None or self.workers > 1)
                bits = _run_tiles(problem, tiles, self.executor if parallel else None,
                                  self.workers, self.progress and len(tiles) > 8)
            for (ka, kb), t in zip(real, tiles, strict=True):
                m = bits[t.index]
                self.stats.cells_checked += m.shape[0] * m.shape[1]
                self.blocks[(ka, kb)] = np.packbits(m, axis=1) if m.any() else None
        self.stats.seconds += time.perf_counter() - t0

    def unpacked(self, key_a: str, key_b: str) -> np.ndarray | None:
        """The block as ``bool (n_a, n_b)`` (None: free)."""
        bits = self.block(key_a, key_b)
        if bits is None:
            return None
        nb = self.piece(1, key_b).n_steps
        return np.unpackbits(bits, axis=1, count=nb).view(bool)

    def job_pair_census(self) -> dict:
        """The job-piece pairs of the two units (each direction of each course within reach,
        not the same course): how many the swept boxes prove free, how many are computed
        (and how many of those collide somewhere), how many are not computed, and their
        cells. Computes no cell (only the box test)."""
        jobs = sorted(self.courses)
        reach = [[job_key(j, r) for j in jobs for r in (False, True)
                  if self.job_piece(k, j, r) is not None] for k in range(2)]
        out = {"pairs": 0, "free_by_boxes": 0, "computed": 0, "computed_colliding": 0,
               "not_computed": 0, "cells": 0, "cells_free_by_boxes": 0, "cells_computed": 0,
               "cells_not_computed": 0}
        for ka in reach[0]:
            for kb in reach[1]:
                if key_job(ka[1:]) == key_job(kb[1:]):
                    continue
                cells = self.piece(0, ka).n_steps * self.piece(1, kb).n_steps
                out["pairs"] += 1
                out["cells"] += cells
                status = self.status(ka, kb)
                if status == 0 and self.swept_free(ka, kb):
                    out["free_by_boxes"] += 1
                    out["cells_free_by_boxes"] += cells
                elif status == -2:
                    out["not_computed"] += 1
                    out["cells_not_computed"] += cells
                else:
                    out["computed"] += 1
                    out["computed_colliding"] += int(status == 1)
                    out["cells_computed"] += cells
        return out

    # ---------------------------------------------------------------- files
    def save(self, directory: str | Path) -> dict[str, str]:
        """Write ``pieces_u{k}.npz``, ``blocks.npz`` and ``store.json`` into ``directory``;
        returns ``{file name: sha256}``."""
        from robots.files import sha256_file

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        for k in range(2):
            arrays = {}
            for key in sorted(self.pieces[k]):
                p = self.pieces[k][key]
                arrays[f"{key}.q"] = p.q
                arrays[f"{key}.T_world_tcp"] = p.T_world_tcp
                arrays[f"{key}.phase"] = p.phase
                arrays[f"{key}.clean"] = np.array(p.clean)
            atomic_save_npz(d / f"pieces_u{k}.npz", arrays)
        stored = sorted(p for p, b in self.blocks.items() if b is not None)
        atomic_save_npz(d / "blocks.npz", {f"b{i}": self.blocks[p] for i, p in enumerate(stored)})
        index = {
            "format": "fibresim-planning-store/1",
            "digest": self.digest(),
            "clearance_m": self.clearance_m,
            "units": [u.name for u in self.units],
            "unreachable": [sorted(s) for s in self.unreachable],
            "stored_blocks": [[a, b] for a, b in stored],
            "free_pairs": sorted([a, b] for (a, b), v in self.blocks.items() if v is None),
            "stats": self.stats.to_json(),
            "transit_steps": [[k, a, b, n] for (k, a, b), n in sorted(self.transit_steps.items())],
            "transit_lb": [[k, a, b, n] for (k, a, b), n in sorted(self.transit_lb.items())],
        }
        atomic_write_json(d / "store.json", index)
        return {name: sha256_file(d / name)
                for name in ("pieces_u0.npz", "pieces_u1.npz", "blocks.npz", "store.json")}

    def load(self, directory: str | Path) -> bool:
        """Read what :meth:`save` wrote, if it was written for the same inputs; returns
        whether anything was loaded (a store of other inputs is ignored)."""
        from jobs.pieces import Piece

        d = Path(directory)
        if not (d / "store.json").exists():
            return False
        try:
            index = json.loads((d / "store.json").read_text())
        except (OSError, ValueError) as exc:
            raise InputFileError(f"{d / 'store.json'}: unreadable ({exc}); delete it") from None
        if index.get("digest") != self.digest():
            return False
        for k in range(2):
            data = load_npz(d / f"pieces_u{k}.npz")
            keys = sorted({name.rsplit(".", 1)[0] for name in data})
            for key in keys:
                kind = {"j": "job", "t": "transit", "p": "park", "s": "start"}[key[0]]
                p = Piece(self.units[k].name, kind,
                          -1 if key[0] == "p" else key_job(key[1:].split("-")[-1]),
                          data[f"{key}.q"], data[f"{key}.T_world_tcp"],
                          data[f"{key}.phase"].astype(np.int8), bool(data[f"{key}.clean"]))
                self.pieces[k][key] = p
            self.unreachable[k] = {str(key) for key in index["unreachable"][k]}
        blocks = load_npz(d / "blocks.npz")
        for i, (a, b) in enumerate(index["stored_blocks"]):
            bits = blocks[f"b{i}"]
            na, nb = self.pieces[0][a].n_steps, self.pieces[1][b].n_steps
            if bits.dtype != np.uint8 or bits.shape != (na, (nb + 7) // 8):
                raise InputFileError(f"{d / 'blocks.npz'}: block {a} x {b} has shape "
                                     f"{bits.shape}, expected {(na, (nb + 7) // 8)}")
            self.blocks[(a, b)] = bits
        for a, b in index["free_pairs"]:
            self.blocks[(a, b)] = None
        for name, value in index.get("stats", {}).items():
            setattr(self.stats, name, value)
        for k, a, b, n in index.get("transit_steps", []):
            self.transit_steps[(int(k), str(a), str(b))] = int(n)
        for k, a, b, n in index.get("transit_lb", []):
            self.transit_lb[(int(k), str(a), str(b))] = int(n)
        return True


def _run_tiles(problem, tiles, executor, workers, progress) -> dict[int, np.ndarray]:
    """``{tile index: bool block}`` of ``tiles`` of ``problem`` on ``executor``."""
    from tqdm import tqdm

    from sim.collision.executors import run_local, run_serial
    from sim.collision.tiles import unpack_tile

    out: dict[int, np.ndarray] = {}
    bar = tqdm(total=sum(t.shape[0] * t.shape[1] for t in tiles), unit="cells",
               unit_scale=True, desc="job-pair blocks", disable=not progress, smoothing=0.1,
               dynamic_ncols=True)

    def on_done(t, packed):
        out[t.index] = unpack_tile(packed, t.shape)
        bar.update(t.shape[0] * t.shape[1])

    try:
        if executor == "local":
            run_local(problem, tiles, on_done, workers)
        else:
            run_serial(problem, tiles, on_done)
    finally:
        bar.close()
    return out
