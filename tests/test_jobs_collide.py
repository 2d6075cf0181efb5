"""jobs.collide: the box and oriented-box culling never hides a contact FCL reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jobs import make_part
from jobs.collide import Hit, first_collision, obb_apart
from jobs.obstacles import CONTACT_LINKS, collision_bodies
from robots import build_cell, fk_links, preset_cell
from robots.collision import allowed_self_pairs, meshes_closer_than


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    cell_model = build_cell(preset_cell(2), tmp_path_factory.mktemp("cell2"))
    bodies = collision_bodies(cell_model, make_part("wingcover"))
    return cell_model, bodies


def _reference(unit, q, bodies, contact, contact_bodies, clearance_m, self_check):
    """First hit in first_collision's order, by FCL on every pair (no culling)."""
    links = unit.collision_links
    allowed = allowed_self_pairs(unit)
    eye = np.eye(4)
    T = fk_links(unit, q)
    for s in range(len(q)):
        for li, link in enumerate(links):
            for body in bodies:
                if body.name == unit.rail_name and unit.chain.mesh_frame[li] == 0:
                    continue
                if (contact[s] and link.name in CONTACT_LINKS
                        and body.name in contact_bodies):
                    continue
                if meshes_closer_than(link, T[s, li], body, eye, clearance_m):
                    return Hit(s, link.name, body.name)
        if not self_check:
            continue
        for i in range(len(links)):
            for j in range(i + 1, len(links)):
                if (i, j) not in allowed and meshes_closer_than(
                        links[i], T[s, i], links[j], T[s, j], 0.0):
                    return Hit(s, links[i].name, links[j].name)
    return None


@settings(max_examples=15, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.02]), st.booleans())
def test_first_collision_matches_every_pair_fcl(setup, seed, clearance_m, self_check):
    """first_collision gives the same first hit as FCL on every pair, near home and far."""
    cell_model, bodies = setup
    rng = np.random.default_rng(seed)
    unit = cell_model.units[seed % 2]
    # near home (mostly free, near misses) and anywhere within the limits (many contacts)
    spread = rng.choice([0.1, 0.3, 1.0])
    lo, hi = unit.lower, unit.upper
    q = unit.home_q + spread * rng.uniform(-1, 1, (6, unit.dof)) * np.minimum(hi - lo, 2 * math.pi)
    q = np.clip(q, lo, hi)
    contact = rng.random(len(q)) < 0.5
    names = frozenset(b.name for b in bodies if b.name.startswith("part:") or b.name == "mould")
    for s in range(len(q)):  # the first hit of each step (not only the first step's)
        got = first_collision(unit, q, bodies, steps=np.array([s]), contact=contact,
                              contact_links=CONTACT_LINKS, contact_bodies=names,
                              clearance_m=clearance_m, self_check=self_check)
        want = _reference(unit, q[s:s + 1], bodies, contact[s:s + 1], names, clearance_m,
                          self_check)
        assert got == (None if want is None else want._replace(step=s))
    got = first_collision(unit, q, bodies, steps=np.arange(len(q)), contact=contact,
                          contact_links=CONTACT_LINKS, contact_bodies=names,
                          clearance_m=clearance_m, self_check=self_check)
    assert got == _reference(unit, q, bodies, contact, names, clearance_m, self_check)


def test_obb_apart_known_answers():
    """Oriented boxes: apart along a face axis, apart only along a rotated axis, touching."""
    eye, h = np.eye(3), np.full(3, 0.5)
    a = np.zeros(3)
    assert obb_apart(a, eye, h, np.array([1.5, 0, 0]), eye, h, 0.4)
    assert not obb_apart(a, eye, h, np.array([1.5, 0, 0]), eye, h, 0.6)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    # a unit cube turned 45 deg about z, its centre 1.3 m away along the diagonal: world
    # boxes overlap, the true gap along the diagonal is 1.3 - 0.5 * sqrt(2) - 0.5 = 0.093 m
    b = np.array([1.3 * c, 1.3 * s, 0.0])
    gap = 1.3 - 0.5 * math.sqrt(2) - 0.5
    assert obb_apart(a, rot, h, b, eye, h, gap - 1e-3)
    assert not obb_apart(a, rot, h, b, eye, h, gap + 1e-3)
    assert not obb_apart(a, eye, h, np.array([0.9, 0.2, 0.1]), rot, h, 0.0)
