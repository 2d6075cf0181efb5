"""What the cell is: layup units (rail shuttle + 6-joint arm + AFP head), cell layouts, kinematics.

The cell coordinate frame and joint order are documented in :mod:`robots.config`. Importing
this package is light (numpy only); trimesh, yourdfpy, PyBullet and FCL load on first use.
"""

from .build import ChainModel as ChainModel
from .build import build_cell as build_cell
from .build import read_chain_model as read_chain_model
from .cell_toml import load_cell_toml as load_cell_toml
from .cell_toml import save_cell_toml as save_cell_toml
from .clock import DT_S as DT_S
from .config import LAYOUTS as LAYOUTS
from .config import CellConfig as CellConfig
from .config import HeadConfig as HeadConfig
from .config import MouldConfig as MouldConfig
from .config import RailConfig as RailConfig
from .config import T_world_mould_face as T_world_mould_face
from .config import UnitConfig as UnitConfig
from .config import fuselage_cell as fuselage_cell
from .config import one_rail_cell as one_rail_cell
from .config import preset_cell as preset_cell
from .errors import ConfigError as ConfigError
from .errors import FibreSimError as FibreSimError
from .errors import InputFileError as InputFileError
from .errors import RobotModelError as RobotModelError
from .errors import UnreachableError as UnreachableError
from .kinematics import fk_chain_links as fk_chain_links
from .kinematics import fk_chain_tcp as fk_chain_tcp
from .kinematics import fk_links as fk_links
from .kinematics import fk_tcp as fk_tcp
from .kinematics import jacobian_tcp as jacobian_tcp
from .kinematics import program_columns as program_columns
from .model import CellModel as CellModel
from .model import MeshBody as MeshBody
from .model import UnitModel as UnitModel

_LAZY = {"solve_ik": "ik", "solve_ik_trajectory": "ik", "IKResult": "ik",
         "unit_collisions": "collision", "unit_collision_mask": "collision",
         "unit_distance": "collision", "unit_pair_distance": "collision"}


def __getattr__(name: str):
    # numba (IK) and FCL (collision) load only when their functions are first asked for.
    if name in _LAZY:
        import importlib

        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
