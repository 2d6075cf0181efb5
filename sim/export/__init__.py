"""Datasets for RL training: many geometry-generated scenarios in Parquet/HDF5 and Minari.

``export_dataset(ExportConfig(count=N, ...), out_dir)`` draws N distinct scenarios from a seeded
:class:`ScenarioDistribution`, computes each one's collision matrices from geometry and its
exact optimal schedule, and writes shards, Minari datasets, ``stats.json`` and a manifest with
checksums. Light on import (numpy only): pyarrow, h5py, minari, Ray and the geometry stack load
when used.
"""

from .errors import CorruptShardError as CorruptShardError
from .errors import DatasetFileError as DatasetFileError
from .errors import ExportConfigError as ExportConfigError
from .formats import iter_dataset as iter_dataset
from .formats import load_manifest as load_manifest
from .formats import read_shard as read_shard
from .formats import verify_dataset as verify_dataset
from .minari_export import MINARI_DATASET_IDS as MINARI_DATASET_IDS
from .minari_export import load_minari as load_minari
from .runner import ExportConfig as ExportConfig
from .runner import ExportResult as ExportResult
from .runner import export_dataset as export_dataset
from .scenario_record import ScenarioRecord as ScenarioRecord
from .scenario_record import load_scenario_record as load_scenario_record
from .scenarios import Scenario as Scenario
from .scenarios import ScenarioDistribution as ScenarioDistribution
from .scenarios import draw_scenario as draw_scenario
from .scenarios import load_distribution as load_distribution
from .scenarios import scenario_hash as scenario_hash
from .stats import dataset_stats as dataset_stats
from .stats import format_stats as format_stats
