"""Build a cell: compose each layup unit into one URDF (yourdfpy) and read it back as arrays.

Unit ``k``'s URDF ``<workdir>/robot{k}.urdf`` (whatever the unit's name) is self-contained and
placed in the world: root link ``world``, a prismatic joint ``rail`` along world ``x``
(``q[0]`` = world x of the carriage centre), the carriage (box platform + riser column, box
collisions), the arm from example-robot-data with its link and joint names as they are (its
``ee_link``/``base``/``world`` helpers dropped), the AFP head parts as STL files and a ``tcp``
link. Every mesh lives under ``<workdir>/meshes`` (the arm's meshes are copied there) and is
referenced by a path relative to the URDF, so a copied run directory still loads and nothing
outside it is read. PyBullet, yourdfpy, FCL (through
:class:`MeshBody`) and Rerun's URDF importer all read this same file. The kinematics
(:class:`KinematicChain`) and the collision meshes are read back from the written file, so
what every engine sees is what our own FK computes.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .config import GANTRY_BEAM_DEPTH_M, CellConfig, T_world_mould, UnitConfig
from .errors import RobotModelError
from .files import atomic_write_bytes
from .model import CellModel, KinematicChain, MeshBody, UnitModel
from .sources import resolve_arm_urdf, resolve_mesh_uri
from .urdf_io import read_urdf_robot, write_urdf_robot

RAIL_JOINT = "rail"
_ACTUATED = ("revolute", "continuous", "prismatic")
# Mesh formats a URDF may reference (anything else is refused by name, e.g. /etc/passwd).
MESH_SUFFIXES = (".stl", ".dae", ".obj", ".ply", ".glb", ".gltf", ".off")


def unit_file_stem(index: int) -> str:
    """File stem of unit ``index``'s URDF and meshes: ``robot{index}`` (the run layout)."""
    return f"robot{int(index)}"


# Bump when the COLLADA -> STL conversion changes (it names the cached files).
_VISUAL_FORMAT = "v1"


def _visual_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fibresim" / "visuals"


def clean_visual_mesh(source: Path, data: bytes, where: str) -> bytes:
    """A COLLADA visual mesh as one plain binary STL (its scene graph applied, in metres).

    The stock ``.dae`` files repeat ids and reference geometry they do not define, which
    viewers (Rerun's URDF loader) warn about; PyBullet reads no glTF, so STL is the format
    every engine here reads. Converted once per source file (content-addressed cache under
    ``$XDG_CACHE_HOME/fibresim/visuals``), then copied into each cell."""
    import hashlib

    import trimesh

    digest = hashlib.sha256(data).hexdigest()[:24]
    cached = _visual_cache_dir() / f"{digest}_{_VISUAL_FORMAT}.stl"
    if cached.is_file() and not cached.is_symlink():
        return cached.read_bytes()
    try:
        mesh = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="dae", force="mesh",
                            process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types on bad files
        raise RobotModelError(f"{where}: visual mesh {source} cannot be read ({exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RobotModelError(f"{where}: visual mesh {source} has no triangles")
    out = mesh.export(file_type="stl")
    try:
        atomic_write_bytes(cached, out)
    except OSError:
        pass  # a read-only home: convert again next time
    return out


def _copy_arm_mesh(uri: str, arm_path: Path, workdir: Path, where: str,
                   visual: bool = False) -> str:
    """Copy an arm mesh into ``workdir/meshes`` and return its URDF-relative path; a COLLADA
    visual becomes a clean STL (:func:`clean_visual_mesh`)."""
    import hashlib

    from .sources import example_robot_data_dir

    source = resolve_mesh_uri(uri, arm_path)
    if source.suffix.lower() not in MESH_SUFFIXES:
        raise RobotModelError(f"{where}: mesh {uri!r} (resolved to {source}) is not a mesh "
                              f"file ({', '.join(MESH_SUFFIXES)}); refused")
    data = source.read_bytes()
    erd = example_robot_data_dir()
    if erd in source.parents:
        rel = Path("meshes") / "example-robot-data" / source.relative_to(erd)
    else:
        rel = Path("meshes") / "arm" / hashlib.sha256(data).hexdigest()[:16] / source.name
    if visual and source.suffix.lower() == ".dae":
        data = clean_visual_mesh(source, data, where)
        rel = rel.with_suffix(".stl")
    target = workdir / rel
    if not (target.is_file() and not target.is_symlink() and target.read_bytes() == data):
        atomic_write_bytes(target, data)
    return rel.as_posix()


def _origin(xyz=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = xyz
    return T


def _arm_chain_links(robot, base_link: str, flange_link: str, where: str) -> list[str]:
    """Links from ``base_link`` to ``flange_link`` (inclusive) in the arm URDF."""
    parent_of = {j.child: j for j in robot.joints}
    chain = [flange_link]
    while chain[-1] != base_link:
        joint = parent_of.get(chain[-1])
        if joint is None:
            raise RobotModelError(f"{where}: no joint chain from {base_link!r} to "
                                  f"{flange_link!r}")
        chain.append(joint.parent)
    return chain[::-1]


def _write_mesh_stl(mesh, path: Path) -> Path:
    return atomic_write_bytes(path, mesh.export(file_type="stl"))


def compose_unit_urdf(cell: CellConfig, index: int, workdir: str | os.PathLike) -> Path:
    """Write unit ``index``'s composed URDF into ``workdir`` and return its absolute path."""
    import yourdfpy as yd

    from .head import T_flange_tcp, head_parts

    unit: UnitConfig = cell.units[index]
    rail = cell.rail(unit.rail)
    workdir = Path(workdir).resolve()
    arm_path = resolve_arm_urdf(unit.arm_urdf)
    where = f"unit {unit.name!r}, arm URDF {arm_path}"
    arm = read_urdf_robot(arm_path)
    link_names = _arm_chain_links(arm, unit.arm_base_link, unit.arm_flange_link, where)
    arm_links = {link.name: link for link in arm.links}
    arm_joints = [j for j in arm.joints if j.child in link_names[1:]]
    actuated = [j for j in arm_joints if j.type in _ACTUATED]
    if len(actuated) != 6:
        raise RobotModelError(f"{where}: expected 6 actuated joints from {unit.arm_base_link!r} "
                              f"to {unit.arm_flange_link!r}, found {len(actuated)}")

    def material(name, rgba):
        return yd.Material(name=name, color=yd.Color(rgba=np.asarray(rgba, dtype=float)))

    links, joints = [yd.Link(name="world")], []
    # Rail carriage: a platform and a riser column, both boxes, on the moving rail link.
    cx, cy, cz = unit.carriage_size_m
    rx, ry, rz = unit.riser_size_m
    gap = unit.carriage_gap_m
    # The riser sits ``riser_setback_m`` behind the arm axis (away from where the arm faces),
    # so an arm reaching down in front of its pedestal clears it; the base plate overhangs.
    back = -unit.riser_setback_m * np.array([np.cos(unit.facing_rad), np.sin(unit.facing_rad)])
    # on an overhead rail the carriage runs under the beam and the riser hangs from it
    up = -1.0 if rail.overhead else 1.0
    boxes = [("carriage", (cx, cy, cz), (0.0, 0.0, up * (gap + cz / 2))),
             ("riser", (rx, ry, rz), (back[0], back[1], up * (gap + cz + rz / 2)))]
    carriage_mat = material("carriage_grey", (0.35, 0.38, 0.42, 1.0))
    links.append(yd.Link(
        name="carriage",
        inertial=yd.Inertial(origin=_origin((0.0, 0.0, up * (gap + cz / 2))), mass=200.0,
                             inertia=np.diag([20.0, 20.0, 20.0])),
        visuals=[yd.Visual(name=n, origin=_origin(c), geometry=yd.Geometry(box=yd.Box(np.array(s))),
                           material=carriage_mat) for n, s, c in boxes],
        collisions=[yd.Collision(name=n, origin=_origin(c),
                                 geometry=yd.Geometry(box=yd.Box(np.array(s))))
                    for n, s, c in boxes]))
    lo, hi = unit.rail_travel_m
    joints.append(yd.Joint(
        name=RAIL_JOINT, type="prismatic", parent="world", child="carriage",
        origin=_origin((0.0, rail.y_m, rail.height_m)), axis=np.array([1.0, 0.0, 0.0]),
        limit=yd.Limit(effort=5000.0, velocity=unit.rail_vel_m_s, lower=lo, upper=hi)))
    joints.append(yd.Joint(
        name="arm_mount", type="fixed", parent="carriage", child=unit.arm_base_link,
        origin=unit.T_carriage_mount(rail)))
    # The arm, its meshes copied beside the URDF and referenced relatively.
    arm_mat = material("arm_blue", (0.30, 0.50, 0.80, 1.0))
    for name in link_names:
        link = copy.deepcopy(arm_links[name])
        for elems, visual in ((link.visuals, True), (link.collisions, False)):
            for elem in elems:
                if elem.geometry is not None and elem.geometry.mesh is not None:
                    elem.geometry.mesh.filename = _copy_arm_mesh(
                        elem.geometry.mesh.filename, arm_path, workdir,
                        f"{where}, link {name!r}", visual=visual)
        for vis in link.visuals:
            vis.material = arm_mat
        if name == unit.arm_flange_link:
            link.collisions = []
            link.visuals = []
        links.append(link)
    joints.extend(copy.deepcopy(j) for j in arm_joints)
    # The AFP head, one link per part, meshes as STL files beside the URDF.
    stem = unit_file_stem(index)
    head_mass = unit.head.mass_kg
    for part in head_parts(unit.head):
        rel = f"meshes/{stem}_{part.name}.stl"
        _write_mesh_stl(part.mesh, workdir / rel)
        geom = yd.Geometry(mesh=yd.Mesh(filename=rel))
        centre = part.mesh.center_mass if part.mesh.is_volume else part.mesh.centroid
        links.append(yd.Link(
            name=part.name,
            inertial=yd.Inertial(origin=_origin(centre), mass=head_mass / 3,
                                 inertia=np.diag([0.01, 0.01, 0.01])),
            visuals=[yd.Visual(name=part.name, geometry=geom,
                               material=material(f"{part.name}_colour", part.rgba))],
            collisions=[yd.Collision(name=part.name, geometry=copy.deepcopy(geom))]))
        joints.append(yd.Joint(name=f"{part.name}_mount", type="fixed",
                               parent=unit.arm_flange_link, child=part.name, origin=np.eye(4)))
    links.append(yd.Link(name="tcp", inertial=yd.Inertial(origin=np.eye(4), mass=0.001,
                                                          inertia=np.diag([1e-6] * 3))))
    joints.append(yd.Joint(name="tcp_mount", type="fixed", parent=unit.arm_flange_link,
                           child="tcp", origin=T_flange_tcp(unit.head)))
    robot = yd.Robot(name=unit.name, links=links, joints=joints)
    return write_urdf_robot(robot, workdir / f"{stem}.urdf")


def _geometry_mesh(geometry, urdf_path: Path, where: str):
    import trimesh

    if geometry.mesh is not None:
        path = resolve_mesh_uri(geometry.mesh.filename, urdf_path)
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # noqa: BLE001 - trimesh raises many types on bad files
            raise RobotModelError(f"{where}: mesh {path} cannot be read ({exc})") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise RobotModelError(f"{where}: mesh {path} has no triangles")
        scale = geometry.mesh.scale
        if scale is not None:
            mesh.apply_scale(np.broadcast_to(np.asarray(scale, dtype=float), (3,)))
        return mesh
    if geometry.box is not None:
        return trimesh.creation.box(extents=np.asarray(geometry.box.size, dtype=float))
    if geometry.cylinder is not None:
        return trimesh.creation.cylinder(radius=geometry.cylinder.radius,
                                         height=geometry.cylinder.length, sections=32)
    if geometry.sphere is not None:
        return trimesh.creation.icosphere(subdivisions=2, radius=geometry.sphere.radius)
    raise RobotModelError(f"{where}: collision element without geometry")


class ChainModel(NamedTuple):
    """A URDF read as one serial chain of 7 actuated joints: the one URDF tree model.

    ``joint_names (7,)``; ``lower, upper, vel_limit (7,)`` from the URDF limits; the
    collision meshes in tree order (primitives meshed) and the :class:`KinematicChain` that
    :func:`robots.fk_chain_links` poses them with.
    """

    urdf_path: Path
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    vel_limit: np.ndarray
    collision_links: tuple[MeshBody, ...]
    chain: KinematicChain


def read_chain_model(urdf_path: str | os.PathLike, tcp_link: str | None = "tcp",
                     where: str | None = None, n_joints: int = 7) -> ChainModel:
    """Read a placed URDF (one tree, ``n_joints`` actuated joints in one serial chain, fixed
    joints elsewhere) into a :class:`ChainModel`; ``tcp_link`` names the tool frame (None:
    the last joint's frame). A layup unit has 7 joints ``[rail, j1..j6]``."""
    urdf_path = Path(urdf_path).resolve()
    robot = read_urdf_robot(urdf_path)
    where = where or f"URDF {urdf_path}"
    children: dict[str, list] = {}
    child_links = set()
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j)
        child_links.add(j.child)
    roots = [link.name for link in robot.links if link.name not in child_links]
    if len(roots) != 1:
        raise RobotModelError(f"{where}: expected one root link, found {roots}")
    links = {link.name: link for link in robot.links}
    # Walk the tree: every link gets (frame index, pose in that frame).
    frame_of = {roots[0]: (-1, np.eye(4))}
    order = [roots[0]]
    actuated = []
    stack = [roots[0]]
    while stack:
        parent = stack.pop(0)
        f_parent, T_parent = frame_of[parent]
        for j in children.get(parent, []):
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
            if j.type in _ACTUATED:
                if f_parent != len(actuated) - 1:
                    raise RobotModelError(f"{where}: joint {j.name!r} branches the chain; "
                                          "a robot must be one serial chain of joints")
                actuated.append((j, T_parent @ origin))
                frame_of[j.child] = (len(actuated) - 1, np.eye(4))
            elif j.type == "fixed":
                frame_of[j.child] = (f_parent, T_parent @ origin)
            else:
                raise RobotModelError(f"{where}: joint {j.name!r} has unsupported type {j.type!r}")
            order.append(j.child)
            stack.append(j.child)
    if len(actuated) != n_joints:
        raise RobotModelError(f"{where}: expected {n_joints} actuated joints, found "
                              f"{[j.name for j, _ in actuated]}")
    T_prev = np.stack([T for _, T in actuated])
    axis = np.stack([np.asarray(j.axis if j.axis is not None else (1, 0, 0), dtype=float)
                     for j, _ in actuated])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    is_prismatic = np.array([j.type == "prismatic" for j, _ in actuated])
    lower, upper, vel = [], [], []
    for j, _ in actuated:
        lim = j.limit
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
            lower.append(-2 * np.pi)
            upper.append(2 * np.pi)
        else:
            lower.append(float(lim.lower))
            upper.append(float(lim.upper))
        vel.append(float(lim.velocity) if lim is not None and lim.velocity else 1.0)
    # Collision meshes, in tree order.
    meshes, mesh_frame, T_frame_mesh = [], [], []
    for name in order:
        link = links[name]
        f, T_link = frame_of[name]
        for k, coll in enumerate(link.collisions):
            label = coll.name or (name if len(link.collisions) == 1 else f"{name}_{k}")
            mesh = _geometry_mesh(coll.geometry, urdf_path, f"{where}, link {name!r}")
            origin = np.eye(4) if coll.origin is None else np.asarray(coll.origin, dtype=float)
            meshes.append(MeshBody(label, mesh.vertices, mesh.faces, link=name))
            mesh_frame.append(f)
            T_frame_mesh.append(T_link @ origin)
    if tcp_link is None:
        tcp_frame, T_frame_tcp = len(actuated) - 1, np.eye(4)
    elif tcp_link not in frame_of:
        raise RobotModelError(f"{where}: no {tcp_link!r} link")
    else:
        tcp_frame, T_frame_tcp = frame_of[tcp_link]
    chain = KinematicChain(T_prev_joint=T_prev, axis=axis, is_prismatic=is_prismatic,
                           mesh_frame=np.array(mesh_frame, dtype=np.int64),
                           T_frame_mesh=np.stack(T_frame_mesh), tcp_frame=int(tcp_frame),
                           T_frame_tcp=T_frame_tcp)
    return ChainModel(urdf_path, tuple(j.name for j, _ in actuated), np.array(lower),
                      np.array(upper), np.array(vel), tuple(meshes), chain)


def read_unit_model(urdf_path: str | os.PathLike, config: UnitConfig,
                    rail_name: str) -> UnitModel:
    """Read a composed unit URDF back into a :class:`UnitModel` (kinematics + meshes)."""
    urdf_path = Path(urdf_path).resolve()
    where = f"unit {config.name!r}, URDF {urdf_path}"
    model = read_chain_model(urdf_path, where=where)
    lower, upper = model.lower, model.upper
    acc = np.full(7, config.arm_acc_rad_s2)
    acc[0] = config.rail_acc_m_s2
    home_q = np.array([config.home_rail_m, *config.home_arm_q_rad], dtype=float)
    if np.any(home_q < lower - 1e-12) or np.any(home_q > upper + 1e-12):
        raise RobotModelError(f"{where}: home q {home_q.tolist()} outside the joint limits")
    return UnitModel(name=config.name, urdf_path=urdf_path, joint_names=model.joint_names,
                     lower=lower, upper=upper, vel_limit=model.vel_limit, acc_limit=acc,
                     collision_links=model.collision_links, home_q=home_q, chain=model.chain,
                     config=config, rail_name=rail_name)


def static_bodies(cell: CellConfig) -> tuple[MeshBody, ...]:
    """Rails, mould and mould stand as meshes in the world frame."""
    import trimesh

    bodies = []
    for rail in cell.rails:
        length = rail.x_max_m - rail.x_min_m
        mid = (rail.x_min_m + rail.x_max_m) / 2
        if not rail.overhead:
            box = trimesh.creation.box(extents=(length, rail.width_m, rail.height_m))
            box.apply_translation((mid, rail.y_m, rail.height_m / 2))
            bodies.append(MeshBody(rail.name, box.vertices, box.faces))
            continue
        # a gantry beam above height_m, on two square posts just beyond its ends
        d = GANTRY_BEAM_DEPTH_M
        top = rail.height_m + d
        beam = trimesh.creation.box(extents=(length + 2 * d, rail.width_m, d))
        beam.apply_translation((mid, rail.y_m, rail.height_m + d / 2))
        posts = [trimesh.creation.box(extents=(d, d, top)) for _ in range(2)]
        posts[0].apply_translation((rail.x_min_m - d / 2, rail.y_m, top / 2))
        posts[1].apply_translation((rail.x_max_m + d / 2, rail.y_m, top / 2))
        gantry = trimesh.util.concatenate([beam, *posts])
        bodies.append(MeshBody(rail.name, gantry.vertices, gantry.faces))
    mould = cell.mould
    T = T_world_mould(mould)
    box = trimesh.creation.box(extents=mould.size_m, transform=T)
    bodies.append(MeshBody("mould", box.vertices, box.faces))
    if mould.stand_height_m > 0:
        # The stand fills the space from the floor to the mould's lowest point, under its centre.
        bottom = float(box.vertices[:, 2].min())
        height = min(mould.stand_height_m, bottom)
        if height > 1e-6:
            stand = trimesh.creation.box(extents=(mould.size_m[0], mould.stand_width_m, height))
            yaw = np.arctan2(T[1, 0], T[0, 0])
            stand.apply_transform(_origin(
                (mould.centre_m[0], mould.centre_m[1], bottom - height / 2), yaw))
            bodies.append(MeshBody("mould_stand", stand.vertices, stand.faces))
    return tuple(bodies)


def build_cell(cell: CellConfig, workdir: str | os.PathLike) -> CellModel:
    """Compose every unit's URDF into ``workdir`` and return the built :class:`CellModel`."""
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    units = []
    for k, unit in enumerate(cell.units):
        path = compose_unit_urdf(cell, k, workdir)
        units.append(read_unit_model(path, unit, unit.rail))
    return CellModel(config=cell, units=tuple(units), static_bodies=static_bodies(cell),
                     workdir=workdir)
