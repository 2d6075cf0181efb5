"""What each robot does: parts, plies, courses and joint trajectories sampled every 4 ms.

Light to import (numpy only); trimesh, ruckig, PyBullet and FCL load on first use.
"""

from .courses import Course as Course
from .courses import plan_courses as plan_courses
from .courses import plan_ply_courses as plan_ply_courses
from .errors import CourseError as CourseError
from .errors import JobError as JobError
from .errors import JointJumpError as JointJumpError
from .errors import JointLimitError as JointLimitError
from .errors import JointVelocityError as JointVelocityError
from .errors import PartError as PartError
from .errors import PartFileError as PartFileError
from .errors import ProgramError as ProgramError
from .errors import StaticCollisionError as StaticCollisionError
from .errors import UnreachableCourseError as UnreachableCourseError
from .parts import PART_NAMES as PART_NAMES
from .parts import Part as Part
from .parts import load_part_mesh as load_part_mesh
from .parts import make_part as make_part
from .parts import place_on_mould as place_on_mould
from .plies import Ply as Ply
from .plies import PlyBook as PlyBook
from .plies import default_plybook as default_plybook
from .programs import PHASES as PHASES
from .programs import JobConfig as JobConfig
from .programs import Program as Program
from .programs import cell_parts as cell_parts
from .programs import load_program as load_program
from .programs import plan_programs as plan_programs
from .programs import save_program as save_program
from .programs import tcp_frames as tcp_frames
from .programs import validate_program as validate_program
from .timing import DT_S as DT_S
from .timing import speed_profile as speed_profile
