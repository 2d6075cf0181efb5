"""What each robot does: parts, plies, courses and joint trajectories sampled every 4 ms.

Pipeline (each step a pure function on frozen dataclasses and plain arrays):

- :func:`make_part` -> :class:`Part`: ``wingcover`` (default), ``fuselage``, ``coupon`` or an
  STL/OBJ/PLY file (:func:`load_part_mesh`), laid on the preset mould's -y face
  (:func:`place_on_mould`); :func:`cell_parts` adds the mirror image for units on the other
  rail of the double-sided mould.
- :class:`PlyBook` of :class:`Ply` (angle, tows, tow width -> band width, start offset);
  :func:`default_plybook` is 90/0/45/-45 with 16 quarter-inch tows (101.6 mm bands).
- :func:`plan_ply_courses` / :func:`plan_courses` -> :class:`Course`: parallel geodesic
  bands on the exact surface, clipped to the part edge, 5 mm arc-length samples.
- :func:`speed_profile`: arc length at every 4 ms step of a ramped constant-speed move.
- :func:`plan_programs` (``cell_model, part, plybook, JobConfig, seed``) -> one
  :class:`Program` per unit: ``t, q (T, 7), T_world_tcp (T, 4, 4), job_id, phase`` (codes
  in :data:`PHASES`), ``can_wait``, ``joint_names``, ``jobs``; validated by
  :func:`validate_program`; :func:`save_program` / :func:`load_program` as ``.npz``.
- :func:`ply_barriers` (:mod:`jobs.barriers`): the ply order across units as
  :class:`Barrier` ordering constraints between programs (``scheduler.with_barriers``).

- :mod:`jobs.pieces`: program pieces for job-level planning (:func:`course_tasks`,
  :func:`job_piece`, :func:`start_piece`, :func:`transit_piece`, :func:`park_piece`,
  :func:`compose_program`).

- :func:`compile_kernels`: the programs stage's numba kernels compiled (or loaded from
  numba's cache) once per process, in two processes at once, before planning forks.

Light to import (numpy only); scipy, trimesh, ruckig, numba IK and FCL load on first use.
"""

from .assignment import cell_parts as cell_parts
from .barriers import Barrier as Barrier
from .barriers import broken_barriers as broken_barriers
from .barriers import ply_barriers as ply_barriers
from .clearance import ClearanceConflict as ClearanceConflict
from .clearance import clearance_conflicts as clearance_conflicts
from .config import JobConfig as JobConfig
from .courses import Course as Course
from .courses import plan_courses as plan_courses
from .courses import plan_ply_courses as plan_ply_courses
from .errors import CourseError as CourseError
from .errors import JobError as JobError
from .errors import JointAccelerationError as JointAccelerationError
from .errors import JointJerkError as JointJerkError
from .errors import JointJumpError as JointJumpError
from .errors import JointLimitError as JointLimitError
from .errors import JointVelocityError as JointVelocityError
from .errors import PartError as PartError
from .errors import PartFileError as PartFileError
from .errors import ProgramError as ProgramError
from .errors import StaticCollisionError as StaticCollisionError
from .errors import UnreachableCourseError as UnreachableCourseError
from .frames import tcp_frames as tcp_frames
from .kernels import compile_kernels as compile_kernels
from .parts import PART_NAMES as PART_NAMES
from .parts import Part as Part
from .parts import load_part_mesh as load_part_mesh
from .parts import make_part as make_part
from .parts import place_on_mould as place_on_mould
from .phases import PHASES as PHASES
from .pieces import CourseTasks as CourseTasks
from .pieces import Piece as Piece
from .pieces import compose_program as compose_program
from .pieces import course_tasks as course_tasks
from .pieces import job_piece as job_piece
from .pieces import park_piece as park_piece
from .pieces import start_piece as start_piece
from .pieces import transit_piece as transit_piece
from .planner import plan_programs as plan_programs
from .plies import Ply as Ply
from .plies import PlyBook as PlyBook
from .plies import default_plybook as default_plybook
from .program import Program as Program
from .program import load_program as load_program
from .program import save_program as save_program
from .timing import DT_S as DT_S
from .timing import speed_profile as speed_profile
from .validation import validate_program as validate_program
