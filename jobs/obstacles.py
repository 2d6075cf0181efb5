"""What a unit's moves are checked against: the static cell plus the part's mesh tiles, and
the collision checks of a job (roller contact allowed) and of a transit."""

from __future__ import annotations

import numpy as np

from .config import JobConfig
from .parts import Part

# head meshes that may touch the part and the mould while laying
CONTACT_LINKS = frozenset({"afp_roller"})


def job_collides(unit, q: np.ndarray, phase: np.ndarray, cfg: JobConfig, bodies) -> bool:
    """Whether the approach-layup-retract joints ``q`` hit the unit itself or the cell
    (roller contact with the part and mould allowed), checked every few steps."""
    from .collide import first_collision

    if not cfg.check_collisions:
        return False
    steps = np.unique(np.r_[np.arange(0, len(q), 4 * cfg.collision_stride), len(q) - 1])
    names = frozenset(b.name for b in bodies if b.name.startswith("part:") or b.name == "mould")
    hit = first_collision(unit, q, bodies, steps=steps, contact=np.ones(len(q), dtype=bool),
                          contact_links=CONTACT_LINKS, contact_bodies=names,
                          clearance_m=cfg.clearance_m)
    return hit is not None


def transit_collides(unit, path, cfg: JobConfig, bodies) -> bool:
    from .collide import first_collision

    if not cfg.check_collisions or not bodies:
        return False
    steps = np.unique(np.r_[np.arange(0, len(path), cfg.collision_stride), len(path) - 1])
    hit = first_collision(unit, path, bodies, steps=steps,
                          contact=np.zeros(len(path), dtype=bool), clearance_m=cfg.clearance_m)
    return hit is not None


def collision_bodies(cell_model, part: Part):
    """The cell's static bodies plus the part's mesh (one body per part object, so its FCL
    model is built once)."""
    from robots.model import MeshBody

    tiles = part.__dict__.get("_mesh_tiles")
    if tiles is None:
        # tiles (about 0.5 m square) so that box culling skips most of a large part
        v, f = part.vertices_world, part.faces
        centre = v[f].mean(axis=1)
        lo, hi = centre.min(axis=0), centre.max(axis=0)
        n_bins = np.maximum(1, np.ceil((hi - lo) / 0.5)).astype(int)
        key = np.minimum(((centre - lo) / np.maximum(hi - lo, 1e-9) * n_bins).astype(int),
                         n_bins - 1)
        flat = np.ravel_multi_index(key.T, n_bins)
        tiles = []
        for k in np.unique(flat):
            faces = f[flat == k]
            used, inverse = np.unique(faces, return_inverse=True)
            tiles.append(MeshBody(f"part:{part.name}", v[used], inverse.reshape(-1, 3)))
        tiles = tuple(tiles)
        part.__dict__["_mesh_tiles"] = tiles
    return tuple(cell_model.static_bodies) + tiles
