"""Reading URDF files safely into yourdfpy's data model, with clear errors.

URDFs handed to us are untrusted: the XML parser resolves no entities, loads no DTD and
touches no network. yourdfpy's own loader is used only for the element-to-dataclass step.
"""

from __future__ import annotations

from pathlib import Path

from .errors import RobotModelError


def parse_urdf_xml(path: str | Path):
    """Parse an untrusted URDF file into its ``<robot>`` lxml element, comments dropped.

    No entity expansion, no DTD, no network; ``RobotModelError`` naming the file when it is
    missing, not well-formed XML, or not a ``<robot>``.
    """
    from lxml import etree

    path = Path(path)
    if not path.is_file():
        raise RobotModelError(f"URDF {path}: file not found")
    parser = etree.XMLParser(remove_blank_text=True, resolve_entities=False, no_network=True,
                             load_dtd=False, huge_tree=False, remove_comments=True)
    try:
        root = etree.parse(str(path), parser=parser).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise RobotModelError(f"URDF {path}: not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"URDF {path}: root element is <{root.tag}>, expected <robot>")
    return root


def read_urdf_robot(path: str | Path):
    """Parse ``path`` into a ``yourdfpy.Robot`` (no meshes loaded); ``RobotModelError`` if bad."""
    import yourdfpy

    path = Path(path)
    root = parse_urdf_xml(path)
    try:
        robot = yourdfpy.URDF._parse_robot(xml_element=root)
    except (ValueError, TypeError, AttributeError, KeyError) as exc:
        raise RobotModelError(f"URDF {path}: cannot be read as a robot ({exc})") from None
    links = {link.name for link in robot.links}
    for joint in robot.joints:
        for end in (joint.parent, joint.child):
            if end not in links:
                raise RobotModelError(f"URDF {path}: joint {joint.name!r} refers to unknown "
                                      f"link {end!r}")
    return robot


def write_urdf_robot(robot, path: str | Path) -> Path:
    """Write a ``yourdfpy.Robot`` as URDF text, atomically."""
    import yourdfpy
    from lxml import etree

    from .files import atomic_write_bytes

    # The null handler writes mesh filenames exactly as given (relative to the URDF); the
    # default one would try to resolve them against the current directory.
    urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False,
                         filename_handler=yourdfpy.filename_handler_null)
    data = etree.tostring(urdf.write_xml(), xml_declaration=True, pretty_print=True,
                          encoding="utf-8")
    return atomic_write_bytes(path, data)


def _mesh_file(uri: str, urdf_path: Path) -> Path:
    """Where a ``<mesh filename>`` points (``package://example-robot-data/...``, ``file://``,
    absolute, or relative to the URDF), symlinks resolved; no existence check."""
    from urllib.parse import unquote, urlparse

    if uri.startswith("package://"):
        package, _, sub = uri[len("package://"):].partition("/")
        if package != "example-robot-data":
            raise RobotModelError(f"URDF {urdf_path}: mesh {uri!r}: package {package!r} is not "
                                  "a known robot-description package (example-robot-data)")
        from .sources import example_robot_data_dir

        return (example_robot_data_dir().parent / sub).resolve()
    if uri.startswith("file://"):
        uri = unquote(urlparse(uri).path)
    path = Path(uri)
    return (path if path.is_absolute() else urdf_path.parent / path).resolve()


def check_urdf_file(path: str | Path, allowed_roots: tuple[Path, ...] = ()) -> None:
    """Validate an untrusted URDF before an engine (PyBullet, Rerun) reads it.

    One tree: unique link and joint names, every joint's parent and child a known link, each
    link the child of at most one joint, exactly one root, no cycle. Every ``<mesh>`` must be
    a mesh file (by suffix) that exists inside ``allowed_roots`` or the installed
    example-robot-data package, after resolving symlinks, so that a URDF cannot make a
    recording embed, or an engine read, an arbitrary local file. ``RobotModelError`` names
    the file and the offending element."""
    from .build import MESH_SUFFIXES
    from .sources import example_robot_data_dir

    path = Path(path)
    root = parse_urdf_xml(path)
    where = f"URDF {path}"
    links = [e.get("name") for e in root.findall("link")]
    if not links or any(not n for n in links):
        raise RobotModelError(f"{where}: every <link> needs a name, and there must be one")
    if len(set(links)) != len(links):
        dup = sorted({n for n in links if links.count(n) > 1})
        raise RobotModelError(f"{where}: duplicate link names {dup}")
    parent_of: dict[str, str] = {}
    joint_names = set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        parent, child = joint.find("parent"), joint.find("child")
        if not name or parent is None or child is None:
            raise RobotModelError(f"{where}: joint {name!r} needs a name, <parent> and <child>")
        if name in joint_names:
            raise RobotModelError(f"{where}: duplicate joint name {name!r}")
        joint_names.add(name)
        p, c = parent.get("link"), child.get("link")
        for end in (p, c):
            if end not in links:
                raise RobotModelError(f"{where}: joint {name!r} refers to unknown link {end!r}")
        if c in parent_of:
            raise RobotModelError(f"{where}: link {c!r} is the child of two joints")
        parent_of[c] = p
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise RobotModelError(f"{where}: expected exactly one root link, found {roots}; a "
                              "placed robot is one tree (regenerate it with `sim generate`)")
    for link in links:
        seen = {link}
        node = link
        while node in parent_of:
            node = parent_of[node]
            if node in seen:
                raise RobotModelError(f"{where}: the joints form a cycle through {link!r}")
            seen.add(node)
    try:
        erd = (example_robot_data_dir(),)
    except RobotModelError:
        erd = ()
    roots_ok = tuple(Path(r).resolve() for r in allowed_roots) + erd
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename") or ""
        target = _mesh_file(uri, path)
        if target.suffix.lower() not in MESH_SUFFIXES:
            raise RobotModelError(f"{where}: mesh {uri!r} is not a mesh file "
                                  f"({', '.join(MESH_SUFFIXES)}); refused")
        if not any(r == target or r in target.parents for r in roots_ok):
            raise RobotModelError(
                f"{where}: mesh {uri!r} resolves to {target}, outside the run directory and "
                "the known robot-description packages; refused (regenerate the run with "
                "`sim generate`, which copies every mesh into robots/meshes)")
        if not target.is_file():
            raise RobotModelError(f"{where}: mesh {uri!r} not found (resolved to {target})")
