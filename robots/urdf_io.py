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

    urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    data = etree.tostring(urdf.write_xml(), xml_declaration=True, pretty_print=True,
                          encoding="utf-8")
    return atomic_write_bytes(path, data)
