"""Ply books: the stacking sequence of a part, one fibre angle and tow set-up per ply.

Angles are in degrees about the surface normal (right hand, seen from the layup side) from
the part's reference axis (its 0-degree direction, the part frame's x for the library
parts). A course is one pass of the head laying ``tow_count`` tows of ``tow_width_m`` side by
side, so the course band is ``tow_count * tow_width_m`` wide; neighbouring courses of a ply
are offset by one band. ``start_offset_m`` shifts the whole course family sideways (measured
on the surface, from the part centre) so that plies of the same angle do not stack their
course edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError


@dataclass(frozen=True)
class Ply:
    """One ply: fibre ``angle_deg``, ``tow_count`` tows of ``tow_width_m``, ``start_offset_m``."""

    angle_deg: float
    tow_count: int = 16
    tow_width_m: float = 0.00635  # 1/4 inch tows
    start_offset_m: float = 0.0
    name: str = ""

    def __post_init__(self):
        label = self.name or f"{self.angle_deg:g} deg"
        if not np.isfinite(self.angle_deg) or not -180.0 <= self.angle_deg <= 180.0:
            raise ConfigError(f"ply {label!r}: angle_deg {self.angle_deg} must be in [-180, 180]")
        if int(self.tow_count) != self.tow_count or not 1 <= self.tow_count <= 64:
            raise ConfigError(f"ply {label!r}: tow_count {self.tow_count} must be an integer 1-64")
        if not (np.isfinite(self.tow_width_m) and 0.001 <= self.tow_width_m <= 0.1):
            raise ConfigError(
                f"ply {label!r}: tow_width_m {self.tow_width_m} must be 0.001-0.1 m (metres!)"
            )
        if not np.isfinite(self.start_offset_m):
            raise ConfigError(f"ply {label!r}: start_offset_m must be finite")
        if not self.name:
            object.__setattr__(self, "name", f"{self.angle_deg:+g}")

    @property
    def band_width_m(self) -> float:
        """Width of one course band in metres (``tow_count * tow_width_m``)."""
        return self.tow_count * self.tow_width_m


@dataclass(frozen=True)
class PlyBook:
    """The ordered plies of a part (first ply laid first)."""

    plies: tuple[Ply, ...]

    def __post_init__(self):
        if not self.plies:
            raise ConfigError("ply book: at least one ply is needed")
        object.__setattr__(self, "plies", tuple(self.plies))
        for i, ply in enumerate(self.plies):
            if not isinstance(ply, Ply):
                raise ConfigError(f"ply book: entry {i} is {type(ply).__name__}, not a Ply")

    def __len__(self) -> int:
        return len(self.plies)

    def __getitem__(self, index: int) -> Ply:
        return self.plies[index]

    @classmethod
    def from_angles(
        cls,
        angles_deg: tuple[float, ...] | list[float],
        *,
        tow_count: int = 16,
        tow_width_m: float = 0.00635,
        stagger_m: float = 0.0,
    ) -> PlyBook:
        """A ply book from fibre angles; ply ``i`` is offset by ``i * stagger_m``."""
        return cls(tuple(
            Ply(float(a), tow_count, tow_width_m, start_offset_m=i * stagger_m)
            for i, a in enumerate(angles_deg)
        ))

    def to_dict(self) -> dict:
        """Plain-JSON form (for manifests)."""
        return {"plies": [
            {"name": p.name, "angle_deg": p.angle_deg, "tow_count": p.tow_count,
             "tow_width_m": p.tow_width_m, "start_offset_m": p.start_offset_m}
            for p in self.plies
        ]}

    @classmethod
    def from_dict(cls, data: dict) -> PlyBook:
        """Inverse of :meth:`to_dict`; clear error on a malformed entry."""
        try:
            entries = data["plies"]
            return cls(tuple(Ply(**dict(e)) for e in entries))
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"ply book: malformed description ({exc})") from None


def default_plybook() -> PlyBook:
    """Quasi-isotropic 0/45/-45/90 with 16 quarter-inch tows (101.6 mm band), 25 mm stagger."""
    return PlyBook.from_angles((90.0, 0.0, 45.0, -45.0), stagger_m=0.0254)
