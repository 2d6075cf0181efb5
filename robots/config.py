"""Cell configuration: rails, layup units, the AFP head and the mould, as frozen dataclasses.

The cell coordinate frame (every other package reads this)
-----------------------------------------------------------
- World ``z`` is up, the floor is ``z = 0``; metres and radians throughout.
- Every rail runs along world ``x``. A rail is a straight floor track at ``y = rail.y_m`` from
  ``x_min_m`` to ``x_max_m``; its top is ``rail.height_m`` above the floor.
- The rail joint value ``q[0]`` of a unit IS the world ``x`` of its carriage centre (so two
  units on one rail never pass each other when ``q_a[0] < q_b[0]`` holds; the carriages are
  real collision boxes, and if a program made them pass they would collide).
- The mould is a box (a suspended, double-sided moulding tool as in the DLR GroFi cell the
  source describes: "workpieces can be suspended between two rails"). By default it stands
  upright, centred on ``x = 0, y = 0``, its large faces normal to world ``y``; the rails run
  beside it at ``y < 0`` (rail_0) and, for 3-4 robots, ``y > 0`` (rail_1). The mould pose and
  size are parameters (:class:`MouldConfig`), so a flat table mould works too.
- The part lies on a mould face. :func:`T_world_mould_face` gives the face frame for side
  ``-1`` (the face towards ``-y``, worked by rail_0) or ``+1``: origin at the face centre,
  ``x`` along the span (to the right as seen by a robot facing the face), ``y`` up the face
  (the chord direction), ``z`` the outward normal (towards the robots). Build the part surface
  in this frame as if it lay flat with its normal ``+z`` and transform it into the world.
- The default 2-unit cell reaches a part of up to about 6 m span x 2 m chord on the ``-y`` face
  (checked in ``tests/test_robots_ik.py``).

Joint order of every unit: ``[rail, shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2,
wrist_3]`` (rail in metres, the rest in radians).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ConfigError

DEFAULT_ARM_URDF = "ur_description/urdf/ur10_robot.urdf"

# Unit, rail and cell names become parts of file names, entity paths and frame names: a
# letter, then letters, digits, ``_`` or ``-`` (at most 64 characters).
SAFE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")


def check_name(name: object, where: str) -> str:
    """``name`` if it matches :data:`SAFE_NAME`, else :class:`ConfigError` naming ``where``."""
    if not isinstance(name, str) or SAFE_NAME.fullmatch(name) is None:
        raise ConfigError(f"{where}: name {name!r} is not allowed; use a letter followed by "
                          "letters, digits, '_' or '-' (at most 64 characters), e.g. 'left'")
    return name


@dataclass(frozen=True)
class HeadConfig:
    """Dimensions of the automated-fibre-placement head on the flange [m].

    Sized for a UR10 (10 kg payload): a compact 4-tow head of about 6 kg. The head frame is
    the arm's flange frame (``tool0``: ``z`` out of the flange). The body is a box on the
    flange axis, a narrower nose carries the compaction roller, the creel / feed housing (tow
    spools and the feed path) hangs on the ``-x`` side (upstream of the layup direction), the
    roller axis is along ``y``. The TCP is on the roller's contact line: ``length_m`` along
    flange ``z``, with ``z`` the compaction direction and ``x`` the layup direction.
    """

    body_size_m: tuple[float, float, float] = (0.14, 0.12, 0.20)
    nose_size_m: tuple[float, float, float] = (0.08, 0.09, 0.06)
    creel_size_m: tuple[float, float, float] = (0.12, 0.14, 0.16)
    roller_radius_m: float = 0.035
    roller_width_m: float = 0.08
    mass_kg: float = 6.0

    @property
    def length_m(self) -> float:
        """Flange to TCP (roller contact line) along the flange ``z`` axis [m]."""
        return self.body_size_m[2] + self.nose_size_m[2] + self.roller_radius_m


@dataclass(frozen=True)
class RailConfig:
    """A straight rail along world ``x`` at ``y = y_m``.

    A floor rail (the default) is a track of ``width_m`` whose top is ``height_m`` above the
    floor; its carriages ride on top and their arms stand upright. An ``overhead`` rail is a
    gantry beam (``width_m`` wide, :data:`GANTRY_BEAM_DEPTH_M` deep) whose underside is
    ``height_m`` above the floor, on two posts beyond its ends; its carriages run under the
    beam and their arms hang from the carriage, base upside down (a ceiling mount, a fixed
    joint in the unit's URDF).
    """

    name: str
    y_m: float
    x_min_m: float
    x_max_m: float
    height_m: float = 0.12
    width_m: float = 0.6
    overhead: bool = False


GANTRY_BEAM_DEPTH_M = 0.3  # depth of an overhead rail's beam (and side of its square posts)


@dataclass(frozen=True)
class UnitConfig:
    """One layup unit: a carriage on a rail, a riser column, a 6-joint arm and the AFP head.

    ``facing_rad`` is the yaw of the arm base about world ``z`` (``+pi/2``: the arm's base
    ``x`` axis points along world ``+y``, towards the mould from rail_0). ``rail_travel_m`` is
    the carriage-centre travel along world ``x``; units sharing a rail may have overlapping
    travel, their carriages then collide, which is part of the geometry. ``home_arm_q_rad``
    holds the 6 arm joints at home; ``alt_home_arm_q_rad`` (empty, or 6 joints) another IK
    branch of the same home TCP pose that planning may also seed from (a unit between two
    neighbours on one rail reaches each zone boundary on a different shoulder branch).
    ``arm_urdf`` is a path relative to example-robot-data's
    ``robots/`` folder (any 6-joint arm there, e.g. ``ur_description/urdf/ur5_robot.urdf``) or
    an absolute path. ``rail_lead_m`` is how far the carriage runs ahead of the TCP along the
    rail in IK's redundancy resolution (0: the arm base square to the TCP).
    """

    name: str
    rail: str
    home_rail_m: float
    rail_travel_m: tuple[float, float]
    facing_rad: float
    home_arm_q_rad: tuple[float, float, float, float, float, float]
    alt_home_arm_q_rad: tuple[float, ...] = ()
    arm_urdf: str = DEFAULT_ARM_URDF
    arm_base_link: str = "base_link"
    arm_flange_link: str = "tool0"
    carriage_size_m: tuple[float, float, float] = (0.9, 0.8, 0.30)
    riser_size_m: tuple[float, float, float] = (0.25, 0.25, 0.95)
    riser_setback_m: float = 0.12
    rail_lead_m: float = 0.0
    carriage_gap_m: float = 0.01
    rail_vel_m_s: float = 1.0
    rail_acc_m_s2: float = 1.0
    arm_acc_rad_s2: float = 4.0
    head: HeadConfig = field(default_factory=HeadConfig)
    # the arm base's pose relative to its default mount (on top of the riser, base up; on an
    # overhead rail under the hanging riser, base down): a fixed bracket, e.g. the arm bolted
    # to the riser's side face (the fuselage layout's gantry units)
    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def T_carriage_mount(self, rail: RailConfig) -> np.ndarray:
        """Pose (4, 4) of the arm base in the carriage frame (the rail joint's frame, on the
        rail's top, or on an overhead rail its underside): the default mount (riser top,
        base up, x along ``facing_rad``; overhead: riser bottom, base down) composed with
        ``mount_xyz_m`` / ``mount_rpy_rad``."""
        drop = self.carriage_gap_m + self.carriage_size_m[2] + self.riser_size_m[2]
        c, s = math.cos(self.facing_rad), math.sin(self.facing_rad)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[2, 3] = drop
        if rail.overhead:
            T[:3, :3] = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])
            T[2, 3] = -drop
        extra = np.eye(4)
        extra[:3, :3] = rpy_matrix(self.mount_rpy_rad)
        extra[:3, 3] = self.mount_xyz_m
        return T @ extra

    def arm_base_height_m(self, rail: RailConfig) -> float:
        """World ``z`` of the arm base origin [m] (see :meth:`T_carriage_mount`)."""
        return rail.height_m + float(self.T_carriage_mount(rail)[2, 3])


@dataclass(frozen=True)
class MouldConfig:
    """The mould (moulding tool) as a box of ``size_m`` (x, y, z) at ``centre_m``, rotated by
    ``rpy_rad`` (roll, pitch, yaw about fixed world axes), standing on a stand box below it."""

    centre_m: tuple[float, float, float] = (0.0, 0.0, 1.60)
    size_m: tuple[float, float, float] = (7.0, 0.25, 2.6)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stand_height_m: float = 0.30
    stand_width_m: float = 0.6


@dataclass(frozen=True)
class CellConfig:
    """A whole cell: rails, units (in robot order), the mould."""

    name: str
    rails: tuple[RailConfig, ...]
    units: tuple[UnitConfig, ...]
    mould: MouldConfig = field(default_factory=MouldConfig)

    def __post_init__(self) -> None:
        validate_cell(self)

    def rail(self, name: str) -> RailConfig:
        """The rail called ``name``."""
        for rail in self.rails:
            if rail.name == name:
                return rail
        raise ConfigError(f"cell {self.name!r}: no rail named {name!r}; rails: "
                          f"{[r.name for r in self.rails]}")

    def unit_side(self, unit_index: int) -> int:
        """Which mould face unit ``unit_index`` works on: -1 (towards -y) or +1.

        A face whose normal points up (a mould lying as a mandrel or table, e.g. the
        ``fuselage`` layout) is worked from every rail; otherwise each rail works the
        upright face on its side of the mould."""
        for side in (-1, 1):
            if T_world_mould_face(self.mould, side)[2, 2] > 0.7:
                return side
        unit = self.units[unit_index]
        mould_y = self.mould.centre_m[1]
        return -1 if self.rail(unit.rail).y_m < mould_y else 1


def _check_positive(where: str, values) -> None:
    for v in np.atleast_1d(np.asarray(values, dtype=float)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{where}: must be positive and finite, got {values!r}")


def validate_cell(cell: CellConfig) -> None:
    """Raise :class:`ConfigError` naming the field if the cell is inconsistent."""
    where = f"cell {cell.name!r}"
    check_name(cell.name, "cell")
    for rail in cell.rails:
        check_name(rail.name, f"{where}, rail")
    for unit in cell.units:
        check_name(unit.name, f"{where}, unit")
    if not cell.units:
        raise ConfigError(f"{where}: needs at least one unit")
    names = [r.name for r in cell.rails]
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: duplicate rail names {names}")
    unit_names = [u.name for u in cell.units]
    if len(set(unit_names)) != len(unit_names):
        raise ConfigError(f"{where}: duplicate unit names {unit_names}")
    for rail in cell.rails:
        if not rail.x_max_m > rail.x_min_m:
            raise ConfigError(f"{where}, rail {rail.name!r}: x_max_m must exceed x_min_m")
        _check_positive(f"{where}, rail {rail.name!r} height_m/width_m",
                        (rail.height_m, rail.width_m))
    for unit in cell.units:
        uw = f"{where}, unit {unit.name!r}"
        rail = next((r for r in cell.rails if r.name == unit.rail), None)
        if rail is None:
            raise ConfigError(f"{uw}: rail {unit.rail!r} is not one of {names}")
        lo, hi = unit.rail_travel_m
        half = unit.carriage_size_m[0] / 2
        if not lo <= hi:
            raise ConfigError(f"{uw}: rail_travel_m {unit.rail_travel_m} must be (low, high)")
        if lo - half < rail.x_min_m - 1e-9 or hi + half > rail.x_max_m + 1e-9:
            raise ConfigError(f"{uw}: rail_travel_m {unit.rail_travel_m} with a carriage of "
                              f"length {unit.carriage_size_m[0]} leaves rail {rail.name!r} "
                              f"[{rail.x_min_m}, {rail.x_max_m}]")
        if not lo <= unit.home_rail_m <= hi:
            raise ConfigError(f"{uw}: home_rail_m {unit.home_rail_m} outside rail_travel_m "
                              f"{unit.rail_travel_m}")
        if len(unit.home_arm_q_rad) != 6:
            raise ConfigError(f"{uw}: home_arm_q_rad needs 6 values, got "
                              f"{len(unit.home_arm_q_rad)}")
        if len(unit.alt_home_arm_q_rad) not in (0, 6):
            raise ConfigError(f"{uw}: alt_home_arm_q_rad needs 0 or 6 values, got "
                              f"{len(unit.alt_home_arm_q_rad)}")
        _check_positive(f"{uw}: carriage_size_m", unit.carriage_size_m)
        _check_positive(f"{uw}: riser_size_m", unit.riser_size_m)
        _check_positive(f"{uw}: rail_vel_m_s/rail_acc_m_s2/arm_acc_rad_s2",
                        (unit.rail_vel_m_s, unit.rail_acc_m_s2, unit.arm_acc_rad_s2))
        head = unit.head
        _check_positive(f"{uw}: head dimensions", (*head.body_size_m, *head.nose_size_m,
                        *head.creel_size_m, head.roller_radius_m, head.roller_width_m,
                        head.mass_kg))
    # Units on one rail: home positions must leave their carriages apart.
    for rail in cell.rails:
        on_rail = sorted((u for u in cell.units if u.rail == rail.name),
                         key=lambda u: u.home_rail_m)
        for a, b in zip(on_rail, on_rail[1:]):
            gap = (b.home_rail_m - b.carriage_size_m[0] / 2) - (a.home_rail_m
                                                               + a.carriage_size_m[0] / 2)
            if gap <= 0:
                raise ConfigError(f"{where}: units {a.name!r} and {b.name!r} on rail "
                                  f"{rail.name!r} overlap at home (gap {gap:.3f} m)")
    _check_positive(f"{where}: mould size_m", cell.mould.size_m)


def rpy_matrix(rpy_rad) -> np.ndarray:
    """Rotation (3, 3) from roll-pitch-yaw about fixed x, y, z (URDF convention)."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), \
        math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def T_world_mould(mould: MouldConfig) -> np.ndarray:
    """Pose (4, 4) of the mould box centre."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(mould.rpy_rad)
    T[:3, 3] = mould.centre_m
    return T


def T_world_mould_face(mould: MouldConfig, side: int) -> np.ndarray:
    """Pose (4, 4) of the mould face frame on ``side`` (-1: the face towards mould -y, +1).

    Origin at the face centre; ``x`` along the span, ``y`` along mould ``+z`` (up the face),
    ``z`` the outward face normal. See the module docstring.
    """
    if side not in (-1, 1):
        raise ConfigError(f"mould face side must be -1 or +1, got {side!r}")
    T_face = np.eye(4)
    if side == -1:
        T_face[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    else:
        T_face[:3, :3] = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    T_face[1, 3] = side * mould.size_m[1] / 2
    return T_world_mould(mould) @ T_face


# Home arm pose of a UR10 facing the mould (elbow up): TCP 0.25 m off the mould face at the
# face's mid-height (z = 1.6 m), head horizontal, x along the rail. The branch reaches the
# whole 2 m chord (z 0.6-2.6 m) at every ply angle by continuation.
_HOME_ARM_Q = (-0.6061, -1.1101, 2.7430, 1.5087, -0.9647, 0.0)
# The same TCP pose on the other shoulder branch (pan + pi - 2 x 0.6061, lift -pi - lift,
# elbow negated, wrist 1 pi - wrist 1, wrist 2 negated): the upper arm lies on the other side
# of the base, so a unit whose neighbour's zone is on its base +y side (robot1 on rail_0,
# robot3 on rail_1) reaches across the zone boundary without folding its forearm onto the
# head's creel. With the first branch that unit's boundary courses were out of reach.
_HOME_ARM_Q_OTHER_SHOULDER = (0.6061 - math.pi, -math.pi + 1.1101, -2.7430,
                              math.pi - 1.5087, 0.9647, 0.0)


LAYOUTS = ("upright", "one_rail", "fuselage")


def preset_cell(n_robots: int, layout: str = "upright") -> CellConfig:
    """The preset cell for 2, 3 or 4 robots (see the module docstring for the frame).

    ``layout="upright"`` (the default): 2: one rail (rail_0, at ``y = -1.05``) with two units
    along a 7 m x 2.6 m upright mould. 3-4: a second rail (rail_1, ``y = +1.05``) on the
    other side of the mould; 3 puts two units on rail_0 and one on rail_1, 4 puts two on
    each. Rails are 10 m long, so each unit can follow its half of a 6 m span while the two
    carriages stay apart. ``"one_rail"``: all units on rail_0 along the upright mould
    (:func:`one_rail_cell`). ``"fuselage"``: 4 units around a fuselage half-shell on a
    mandrel, two floor rails and two overhead gantry rails (:func:`fuselage_cell`).
    """
    if layout not in LAYOUTS:
        raise ConfigError(f"preset_cell: layout {layout!r} is not one of {LAYOUTS}")
    if layout == "one_rail":
        return one_rail_cell(n_robots)
    if layout == "fuselage":
        return fuselage_cell(n_robots)
    if n_robots not in (2, 3, 4):
        raise ConfigError(f"preset_cell: n_robots must be 2, 3 or 4, got {n_robots!r}")
    rail_y = 1.05
    rails = [RailConfig("rail_0", -rail_y, -5.0, 5.0)]
    if n_robots > 2:
        rails.append(RailConfig("rail_1", rail_y, -5.0, 5.0))
    travel = (-4.5, 4.5)
    left = dict(home_rail_m=-2.0, rail_travel_m=travel)
    right = dict(home_rail_m=2.0, rail_travel_m=travel)
    face_pos_y = dict(rail="rail_0", facing_rad=math.pi / 2)
    face_neg_y = dict(rail="rail_1", facing_rad=-math.pi / 2)
    # the neighbour on the base's -y side: first shoulder branch; on its +y side: the other
    base_minus_y = dict(home_arm_q_rad=_HOME_ARM_Q)
    base_plus_y = dict(home_arm_q_rad=_HOME_ARM_Q_OTHER_SHOULDER)
    units = [UnitConfig(name="robot0", **left, **face_pos_y, **base_minus_y),
             UnitConfig(name="robot1", **right, **face_pos_y, **base_plus_y)]
    if n_robots >= 3:
        units.append(UnitConfig(name="robot2", **right, **face_neg_y, **base_minus_y))
    if n_robots == 4:
        units.append(UnitConfig(name="robot3", **left, **face_neg_y, **base_plus_y))
    return CellConfig(name=f"preset_{n_robots}", rails=tuple(rails), units=tuple(units))


def with_units(cell: CellConfig, **changes) -> CellConfig:
    """The same cell with every unit's fields replaced by ``changes`` (e.g. ``arm_urdf``)."""
    return replace(cell, units=tuple(replace(u, **changes) for u in cell.units))


def one_rail_cell(n_robots: int) -> CellConfig:
    """``n_robots`` (2-4) units on one 10 m rail (rail_0, ``y = -1.05``) along the upright
    mould, homes evenly spread over the wing cover's 4.6 m span: units next to each other
    interact at every zone boundary, so with 3 or more the n-robot solver runs on a real
    tensor. The leftmost unit uses the first shoulder branch (its neighbour on its base -y
    side), the others the other branch (a neighbour on the base +y side); a unit between
    two neighbours may also use the first branch (``alt_home_arm_q_rad``) for the courses
    at its +x boundary, where the other branch folds its forearm onto the head (4 units:
    zones 1.15 m wide, the boundary course about 0.5 m from the arm base)."""
    if n_robots not in (2, 3, 4):
        raise ConfigError(f"one_rail_cell: n_robots must be 2, 3 or 4, got {n_robots!r}")
    rails = (RailConfig("rail_0", -1.05, -5.0, 5.0),)
    span = 4.6
    homes = [-span / 2 + span * (k + 0.5) / n_robots for k in range(n_robots)]
    units = tuple(
        UnitConfig(name=f"robot{k}", rail="rail_0", home_rail_m=round(h, 4),
                   rail_travel_m=(-4.5, 4.5), facing_rad=math.pi / 2,
                   home_arm_q_rad=_HOME_ARM_Q if k == 0 else _HOME_ARM_Q_OTHER_SHOULDER,
                   alt_home_arm_q_rad=_HOME_ARM_Q if 0 < k < n_robots - 1 else ())
        for k, h in enumerate(homes))
    return CellConfig(name=f"one_rail_{n_robots}", rails=rails, units=units)



# Fuselage layout: a fuselage half-shell (crown up, axis along world x) on a mandrel lying on
# the floor, its rims at z = FUSELAGE_RIM_Z_M. Each side of the barrel is worked by two
# units: one on a floor rail lays the side band (the half of the quarter hoop next to the
# rim), one on an overhead gantry rail lays the crown band. One floor-mounted UR10 row
# covers about 54 degrees of such a hoop on one IK branch, so the quarter hoop (90 degrees)
# is split between the two rows. The gantry unit hangs a short column from its carriage and
# has its arm bolted to the column's outer side face (base axis horizontal, pointing away
# from the barrel's mid-plane): its pose relative to the crown band is the floor unit's
# relative to the side band turned 90 degrees about the barrel axis, so the same IK branch
# (the same home joints) covers it.
FUSELAGE_RADIUS_M = 1.0
FUSELAGE_LENGTH_M = 3.0
FUSELAGE_RIM_Z_M = 0.9
FUSELAGE_FLOOR_RAIL_Y_M = 1.8
FUSELAGE_FLOOR_RISER_M = 1.1
FUSELAGE_GANTRY_UNDERSIDE_M = 3.2
FUSELAGE_GANTRY_COLUMN_M = (0.25, 0.25, 0.36)
FUSELAGE_GANTRY_CARRIAGE_M = (0.6, 0.4, 0.25)
FUSELAGE_HOME_X_M = 0.75
# the floor units' home (head 0.25 m off the side band's middle, 67.5 degrees from the
# crown, course direction along x), found by IK; mirrored sides differ by half a turn of
# the tool roll
_HOME_ARM_Q_SIDE_BAND = (-0.607, -0.2847, 2.6377, 1.2557, -1.0158, -0.2597)
_HOME_ARM_Q_SIDE_BAND_MIRROR = (-0.607, -0.2847, 2.6377, 1.2557, -1.0158, 2.8819)


def fuselage_cell(n_robots: int) -> CellConfig:
    """The fuselage half-shell cell (the ``fuselage`` layout); 4 units only.

    The mould is a mandrel lying along world x: a box rolled by -90 degrees so that its
    ``-y`` face points up and carries the half-shell crown up, rims at
    ``z = FUSELAGE_RIM_Z_M`` (the box is narrower than the shell, inside it). Robot order:
    robot0 on rail_0 (floor, ``y = -FUSELAGE_FLOOR_RAIL_Y_M``, riser
    ``FUSELAGE_FLOOR_RISER_M``) lays the ``-y`` side band; robot1 on gantry_0 (overhead,
    ``y < 0``) the ``-y`` crown band; robot2 on gantry_1 the ``+y`` crown band; robot3 on
    rail_1 the ``+y`` side band. Which band a surface point belongs to is decided by the job
    layer (the arm base its normal faces most, ``jobs.assignment``). A gantry unit's arm
    base is the floor unit's of the other side turned by 90 degrees about the barrel axis
    (:data:`FUSELAGE_RIM_Z_M` high, ``y = 0``), its column hangs from the carriage beside it.
    """
    if n_robots != 4:
        raise ConfigError(f"fuselage_cell: the fuselage half-shell layout has 4 units (two "
                          f"per side of the barrel), got n_robots={n_robots!r}; use "
                          "--robots 4, or the upright layout for 2-3 units")
    thickness = FUSELAGE_RIM_Z_M
    width = 2 * FUSELAGE_RADIUS_M - 0.6
    mould = MouldConfig(centre_m=(0.0, 0.0, FUSELAGE_RIM_Z_M - thickness / 2),
                        size_m=(FUSELAGE_LENGTH_M + 0.4, thickness, width),
                        rpy_rad=(-math.pi / 2, 0.0, 0.0), stand_height_m=0.0)
    half = FUSELAGE_LENGTH_M / 2 + 1.0
    x_lo, x_hi = -half - 0.5, half + 0.5
    travel = (-half + 0.5, half - 0.5)
    floor_rails = (RailConfig("rail_0", -FUSELAGE_FLOOR_RAIL_Y_M, x_lo, x_hi),
                   RailConfig("rail_1", FUSELAGE_FLOOR_RAIL_Y_M, x_lo, x_hi))
    floor = [UnitConfig(name="", rail=r.name, home_rail_m=0.0, rail_travel_m=travel,
                        facing_rad=math.pi / 2 if r.y_m < 0 else -math.pi / 2,
                        riser_size_m=(0.25, 0.25, FUSELAGE_FLOOR_RISER_M),
                        home_arm_q_rad=q)
             for r, q in zip(floor_rails, (_HOME_ARM_Q_SIDE_BAND,
                                           _HOME_ARM_Q_SIDE_BAND_MIRROR), strict=True)]
    # gantry unit g works the crown band on the side of floor unit 1 - g: the floor unit's
    # base pose turned by -+90 degrees about the barrel axis
    gantry_rails, gantry = [], []
    cx, cy, cz = FUSELAGE_GANTRY_CARRIAGE_M
    for g, (src, src_rail) in enumerate(zip(floor[::-1], floor_rails[::-1], strict=True)):
        turn = -math.pi / 2 if src_rail.y_m < 0 else math.pi / 2
        R_turn = rpy_matrix((turn, 0.0, 0.0))
        axis = np.array([0.0, 0.0, FUSELAGE_RIM_Z_M])
        T_src = np.eye(4)
        T_src[:3, 3] = (0.0, src_rail.y_m, src_rail.height_m)
        T_src = T_src @ src.T_carriage_mount(src_rail)
        T_want = np.eye(4)
        T_want[:3, :3] = R_turn @ T_src[:3, :3]
        T_want[:3, 3] = R_turn @ (T_src[:3, 3] - axis) + axis
        side = 1.0 if T_want[1, 3] > 0 else -1.0
        # the column's outer face 25 mm inside the base (a mounting plate)
        rail_y = side * (abs(float(T_want[1, 3])) - 0.025 - FUSELAGE_GANTRY_COLUMN_M[1] / 2)
        rail = RailConfig(f"gantry_{g}", round(rail_y, 9),
                          x_lo, x_hi, height_m=FUSELAGE_GANTRY_UNDERSIDE_M, width_m=0.3,
                          overhead=True)
        unit = UnitConfig(name="", rail=rail.name, home_rail_m=0.0, rail_travel_m=travel,
                          facing_rad=0.0, home_arm_q_rad=src.home_arm_q_rad,
                          carriage_size_m=(cx, cy, cz), riser_size_m=FUSELAGE_GANTRY_COLUMN_M,
                          riser_setback_m=0.0)
        T_rail = np.eye(4)
        T_rail[:3, 3] = (0.0, rail.y_m, rail.height_m)
        T_default = T_rail @ unit.T_carriage_mount(rail)
        T_rel = np.linalg.inv(T_default) @ T_want
        unit = replace(unit, mount_xyz_m=tuple(float(v) for v in np.round(T_rel[:3, 3], 9)),
                       mount_rpy_rad=tuple(float(v) for v in np.round(
                           matrix_rpy(T_rel[:3, :3]), 12)))
        gantry_rails.append(rail)
        gantry.append(unit)
    # robot order around the barrel: -y side band, -y crown, +y crown, +y side band
    order = [(floor[0], floor_rails[0]), (gantry[0], gantry_rails[0]),
             (gantry[1], gantry_rails[1]), (floor[1], floor_rails[1])]
    # the -y pair starts over the -x half of the barrel, the +y pair over the +x half (each
    # unit's courses are picked nearest its home first, so the two pairs start apart)
    homes = (-FUSELAGE_HOME_X_M, -FUSELAGE_HOME_X_M, FUSELAGE_HOME_X_M, FUSELAGE_HOME_X_M)
    units = tuple(replace(u, name=f"robot{k}", home_rail_m=h)
                  for k, ((u, _), h) in enumerate(zip(order, homes, strict=True)))
    rails = tuple(r for _, r in order)
    return CellConfig(name="fuselage_4", rails=rails, units=units, mould=mould)


def matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (fixed x, y, z; :func:`rpy_matrix`'s convention) of a rotation
    ``(3, 3)``."""
    R = np.asarray(R, dtype=float)
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    if abs(R[2, 0]) < 1 - 1e-12:
        return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])
    return math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0
