"""The import layers of ARCHITECTURE.md: robots at the ground, jobs and scheduler beside each
other on robots, sim on top; no import points from a lower package to a higher one."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robots", "jobs", "scheduler", "sim")
# What each package may import of ours (itself always). Mirrors ARCHITECTURE.md's table.
ALLOWED = {
    "robots": set(),
    "jobs": {"robots"},
    "scheduler": {"robots"},
    "sim": {"robots", "jobs", "scheduler"},
}


def imported_packages(path: Path, package_dir: Path) -> dict[str, int]:
    """Our top-level packages that ``path`` imports (also inside functions), with a line."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: dict[str, int] = {}
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: stays inside the package unless it climbs out
                depth = len(path.relative_to(package_dir).parts) - 1
                names = ["<outside>"] if node.level > depth + 1 else []
            else:
                names = [node.module or ""]
        for name in names:
            top = name.split(".")[0]
            if top in PACKAGES or top == "<outside>":
                found.setdefault(top, node.lineno)
    return found


def layer_violations(root: Path = ROOT) -> list[str]:
    """Every import from a lower package to a higher (or sideways) one, as ``file:line``."""
    bad = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            for top, line in imported_packages(path, root / package).items():
                if top != package and top not in ALLOWED[package]:
                    bad.append(f"{path.relative_to(root)}:{line} imports {top}")
    return bad


def test_no_import_points_up_or_sideways():
    """robots imports none of ours, jobs and scheduler only robots, sim may import all."""
    assert layer_violations() == []


def test_architecture_md_states_the_same_rule():
    """ARCHITECTURE.md's layer table is the one this test enforces."""
    text = (ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8")
    for package, allowed in ALLOWED.items():
        row = re.search(rf"^\| `{package}` \| (.*?) \|$", text, re.MULTILINE)
        assert row is not None, f"ARCHITECTURE.md has no layer row for {package}"
        listed = set(re.findall(r"`(\w+)`", row.group(1)))
        assert listed == allowed, (package, listed)


def test_the_walker_sees_a_violation(tmp_path):
    """A planted upward import (also a lazy one inside a function) is reported."""
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "robots" / "bad.py").write_text("def f():\n    import sim.cli\n")
    (tmp_path / "scheduler" / "worse.py").write_text("from jobs import Program\n")
    (tmp_path / "sim" / "fine.py").write_text("import scheduler, jobs, robots\n")
    (tmp_path / "jobs" / "climb.py").write_text("from .. import sim\n")
    assert layer_violations(tmp_path) == ["robots/bad.py:2 imports sim",
                                          "jobs/climb.py:1 imports <outside>",
                                          "scheduler/worse.py:1 imports jobs"]


# (test file, module) pairs allowed to import private names while they are being made public
PENDING_PRIVATE: set[tuple[str, str]] = set()


def private_imports(tests_dir: Path = ROOT / "tests") -> list[str]:
    """Every import in the tests of a private module (``_x``) or private name of ours."""
    bad = []
    for path in sorted(tests_dir.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                parts = node.module.split(".")
                if parts[0] not in PACKAGES or (path.name, node.module) in PENDING_PRIVATE:
                    continue
                names = [a.name for a in node.names]
                if any(p.startswith("_") for p in parts) or any(
                        n.startswith("_") and not n.startswith("__") for n in names):
                    bad.append(f"{path.name}:{node.lineno} from {node.module} import "
                               f"{', '.join(names)}")
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split(".")
                    if parts[0] in PACKAGES and any(p.startswith("_") for p in parts):
                        bad.append(f"{path.name}:{node.lineno} import {alias.name}")
    return bad


def test_tests_use_public_names_only():
    """No test imports another package's private module or name (test through the API)."""
    assert private_imports() == []


def test_the_private_import_walker_sees_one(tmp_path):
    """A planted private import is reported."""
    (tmp_path / "test_x.py").write_text("from sim.collision._hidden import f\n"
                                        "from robots.collision import _secret\n")
    assert private_imports(tmp_path) == [
        "test_x.py:1 from sim.collision._hidden import f",
        "test_x.py:2 from robots.collision import _secret"]
