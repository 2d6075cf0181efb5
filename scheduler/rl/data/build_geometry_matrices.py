"""Build ``geometry_matrices.npz`` from collision matrices (``.npy``, bool ``(n1, n2)``).

Usage: ``python -m scheduler.rl.data.build_geometry_matrices NAME=PATH.npy ...`` (the shipped
file's sources are listed in ``scheduler/rl/data/README.md``). The matrices are stored
bit-packed; :func:`scheduler.rl.families.load_geometry_matrices` reads them back.
"""

from __future__ import annotations

import sys

from robots.files import atomic_save_npz, load_npy

from ..families import GEOMETRY_FILE, pack_geometry_matrices


def main(argv: list[str]) -> int:
    mats = {}
    for item in argv:
        name, _, path = item.partition("=")
        mats[name] = load_npy(path).astype(bool)
        print(f"{name}: {mats[name].shape}, {100 * mats[name].mean():.1f} % collision cells")
    atomic_save_npz(GEOMETRY_FILE, pack_geometry_matrices(mats))
    print(f"wrote {GEOMETRY_FILE} ({GEOMETRY_FILE.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
