"""Where the arm descriptions come from: the installed ``example-robot-data`` package.

The URDFs and meshes are read in place (never copied into the repository). The package ships
them under ``<prefix>/share/example-robot-data/robots`` where ``<prefix>`` is its cmeel prefix
inside site-packages; we find it from the package's installed file list, falling back to the
interpreter's site-packages folders.
"""

from __future__ import annotations

import functools
import sysconfig
from pathlib import Path

from .errors import RobotModelError

_SHARE_SUFFIX = ("share", "example-robot-data", "robots")


@functools.cache
def example_robot_data_dir() -> Path:
    """Absolute path of example-robot-data's ``robots/`` folder."""
    candidates: list[Path] = []
    try:
        from importlib import metadata

        for f in metadata.files("example-robot-data") or ():
            parts = Path(str(f)).parts
            for i in range(len(parts) - 2):
                if parts[i:i + 3] == _SHARE_SUFFIX:
                    candidates.append(Path(str(f.locate())).parents[len(parts) - 1 - i])
                    break
            if candidates:
                break
    except Exception:  # noqa: BLE001 - metadata may be missing; fall back below
        pass
    for key in ("purelib", "platlib"):
        candidates.append(Path(sysconfig.get_paths()[key]) / "cmeel.prefix")
    for prefix in candidates:
        robots = prefix.joinpath(*_SHARE_SUFFIX)
        if robots.is_dir():
            return robots.resolve()
    raise RobotModelError(
        "example-robot-data is not installed (no share/example-robot-data/robots folder found); "
        "install it with `pip install example-robot-data`")


def resolve_arm_urdf(arm_urdf: str) -> Path:
    """Absolute path of an arm URDF: absolute as given, else relative to example-robot-data."""
    path = Path(arm_urdf)
    if not path.is_absolute():
        path = example_robot_data_dir() / path
    if not path.is_file():
        raise RobotModelError(f"arm URDF {arm_urdf!r} not found (looked at {path}); give a path "
                              f"relative to {example_robot_data_dir()} or an absolute path")
    return path


def resolve_mesh_uri(uri: str, urdf_path: Path) -> Path:
    """Absolute path of a mesh reference in a URDF (``package://``, ``file://``, relative)."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        package, _, sub = rest.partition("/")
        if package == "example-robot-data":
            path = example_robot_data_dir().parent / sub
        else:
            # A ROS package name: look for it beside the URDF's folders and in the data.
            path = None
            for root in (*urdf_path.parents, example_robot_data_dir()):
                cand = root / package / sub
                if cand.is_file():
                    path = cand
                    break
            if path is None:
                raise RobotModelError(f"{urdf_path}: mesh {uri!r}: package {package!r} not found")
    elif uri.startswith("file://"):
        path = Path(uri[len("file://"):])
    else:
        path = Path(uri)
        if not path.is_absolute():
            path = urdf_path.parent / path
    if not path.is_file():
        raise RobotModelError(f"{urdf_path}: mesh {uri!r} not found (resolved to {path})")
    return path.resolve()
