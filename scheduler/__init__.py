"""When each robot runs: exact and learned schedules over collision matrices (boolean arrays only).

Light on import (numpy and numba only; no torch): ``scheduler.rl`` is imported on demand.
"""

from .barriers import barrier_tiles as barrier_tiles
from .barriers import with_barriers as with_barriers
from .dp import cost_to_go_2d as cost_to_go_2d
from .errors import NoScheduleError as NoScheduleError
from .errors import ScheduleInputError as ScheduleInputError
from .errors import SchedulerError as SchedulerError
from .errors import SpaceTooLargeError as SpaceTooLargeError
from .errors import UnsupportedOptionError as UnsupportedOptionError
from .generate import reallike_matrix as reallike_matrix
from .generate import reallike_pairs as reallike_pairs
from .generate import source_random_matrix as source_random_matrix
from .graph import REPRESENTATIONS as REPRESENTATIONS
from .io import load_space as load_space
from .io import save_space as save_space
from .prioritized import prioritized as prioritized
from .schedule import DT_S as DT_S
from .schedule import Schedule as Schedule
from .schedule import check_path as check_path
from .schedule import path_problem as path_problem
from .schedule import weighted_cost as weighted_cost
from .solve import ALGOS as ALGOS
from .solve import solve as solve
from .space import CoordinationSpace as CoordinationSpace
from .tiled import TiledMatrix as TiledMatrix
