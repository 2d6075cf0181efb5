"""When each robot runs: exact and learned schedules over collision matrices (boolean arrays only).

Light on import (numpy and numba only; no torch): ``scheduler.rl`` is imported on demand.
"""

from .dp import cost_to_go_2d as cost_to_go_2d
from .errors import NoScheduleError as NoScheduleError
from .errors import ScheduleInputError as ScheduleInputError
from .errors import SchedulerError as SchedulerError
from .errors import SpaceTooLargeError as SpaceTooLargeError
from .errors import UnsupportedOptionError as UnsupportedOptionError
from .generate import reallike_matrix as reallike_matrix
from .generate import source_random_matrix as source_random_matrix
