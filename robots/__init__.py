"""What the cell is: layup units (rail shuttle + 6-joint arm + AFP head), cell layouts, kinematics."""

from .errors import ConfigError as ConfigError
from .errors import FibreSimError as FibreSimError
from .errors import InputFileError as InputFileError
from .errors import RobotModelError as RobotModelError
from .errors import UnreachableError as UnreachableError
