"""Dataset shards (Parquet or HDF5) and the JSON manifest that lists them with checksums.

A dataset is a folder with ``manifest.json`` and ``shards/shard-NNNNN.parquet`` (or ``.h5``):
one row (Parquet) or group (HDF5) per scenario. Both are readable without this project (see
``docs/DATASETS.md``): Parquet with pandas/pyarrow, matrices bit-packed into binary cells
(``np.packbits``, row-major, big bit order) beside their shapes; HDF5 with h5py, matrices as
plain ``bool`` datasets. The manifest records the schema, counts and the sha256 and size of
every shard; :func:`verify_dataset` refuses a shard whose bytes differ.

Same records in, same bytes out: no timestamps in either format.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from robots.clock import DT_S
from robots.errors import InputFileError
from robots.files import atomic_write_bytes, atomic_write_json, safe_join, sha256_file

from .errors import CorruptShardError, DatasetFileError, ExportConfigError
from .scenario_record import ScenarioRecord, scenario_record_from_arrays

FORMAT_NAME = "fibresim-scenarios"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SHARD_DIR = "shards"
SUFFIX = {"parquet": ".parquet", "hdf5": ".h5"}
FORMATS = tuple(SUFFIX)

# column -> (arrow type as text, meaning); the same names are the HDF5 attributes/datasets.
SCHEMA: dict[str, tuple[str, str]] = {
    "scenario_id": ("string", "sha256 of the scenario's canonical config (the dedup key)"),
    "index": ("int64", "draw index of the scenario in its seeded distribution"),
    "part": ("string", "part name (wingcover, fuselage, coupon)"),
    "n_robots": ("int8", "number of robots k"),
    "config_json": ("string", "the scenario's full config as JSON"),
    "dt_s": ("float64", "time between two steps [s]: 0.004 x the scenario's step_stride"),
    "step_counts": ("list<int32>", "steps n_k of each robot's program, length k"),
    "pair_a": ("list<int8>", "first robot of each collision matrix, length P = k(k-1)/2"),
    "pair_b": ("list<int8>", "second robot of each collision matrix"),
    "matrix_rows": ("list<int32>", "rows n_a of each matrix"),
    "matrix_cols": ("list<int32>", "columns n_b of each matrix"),
    "matrix_packed": ("list<binary>", "np.packbits(matrix) row-major, big bit order; "
                      "True = robot a at step i and robot b at step j closer than clearance"),
    "collision_fraction": ("list<float64>", "share of colliding cells of each matrix"),
    "can_wait_packed": ("list<binary>", "np.packbits(can_wait_k): robot k may pause at step s"),
    "expert_path": ("list<int32>", "optimal schedule (S, k) flattened row-major"),
    "makespan_steps": ("int32", "optimal makespan S - 1 [steps of dt_s]"),
    "weighted_cost": ("int64", "source's weighted cost (diagonal 1, straight 2) of the path"),
    "sequential_makespan_steps": ("int32", "makespan running the robots one after another"),
    "sequential_free": ("bool", "the sequential schedule is collision-free"),
    "diagonal_makespan_steps": ("int32", "makespan of the pure diagonal (no robot waits)"),
    "diagonal_free": ("bool", "the pure diagonal is collision-free (no coordination needed)"),
    "between_steps_safe": ("list<bool>", "per matrix: the clearance covers both robots' "
                           "largest motion between two steps (no collision hides between "
                           "samples)"),
}


class ShardInfo(NamedTuple):
    """One written shard: relative path, format, rows, bytes, sha256, scenario ids in order."""

    path: str
    format: str
    rows: int
    bytes: int
    sha256: str
    scenario_ids: tuple[str, ...]

    def to_json(self) -> dict:
        """The manifest entry."""
        d = self._asdict()
        d["scenario_ids"] = list(self.scenario_ids)
        return d


def shard_name(shard_index: int, fmt: str) -> str:
    """``shards/shard-00003.parquet``."""
    return f"{SHARD_DIR}/shard-{shard_index:05d}{SUFFIX[fmt]}"


def _part_of(record: ScenarioRecord) -> str:
    return str(record.config.get("part", ""))


def _pack(a: np.ndarray) -> bytes:
    return np.packbits(np.ascontiguousarray(a, dtype=np.bool_), axis=None).tobytes()


def _unpack(data: bytes, shape: tuple[int, ...]) -> np.ndarray:
    n = int(np.prod(shape))
    bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), count=n)
    return bits.reshape(shape).astype(np.bool_)


# ---------------------------------------------------------------------------------------------
# Parquet
# ---------------------------------------------------------------------------------------------
def _arrow_schema():
    import pyarrow as pa

    types = {
        "string": pa.string(), "int64": pa.int64(), "int32": pa.int32(), "int8": pa.int8(),
        "float64": pa.float64(), "bool": pa.bool_(), "list<int32>": pa.list_(pa.int32()),
        "list<int8>": pa.list_(pa.int8()), "list<binary>": pa.list_(pa.binary()),
        "list<float64>": pa.list_(pa.float64()), "list<bool>": pa.list_(pa.bool_()),
    }
    meta = {b"fibresim.format": FORMAT_NAME.encode(),
            b"fibresim.format_version": str(FORMAT_VERSION).encode()}
    return pa.schema([pa.field(name, types[t]) for name, (t, _) in SCHEMA.items()],
                     metadata=meta)


def _row(record: ScenarioRecord) -> dict:
    return {
        "scenario_id": record.scenario_id,
        "index": record.index,
        "part": _part_of(record),
        "n_robots": record.n_robots,
        "config_json": record.config_json,
        "dt_s": DT_S * int(record.config.get("step_stride", 1)),
        "step_counts": list(record.step_counts),
        "pair_a": [a for a, _ in record.pairs],
        "pair_b": [b for _, b in record.pairs],
        "matrix_rows": [m.shape[0] for m in record.matrices],
        "matrix_cols": [m.shape[1] for m in record.matrices],
        "matrix_packed": [_pack(m) for m in record.matrices],
        "collision_fraction": list(record.collision_fractions),
        "can_wait_packed": [_pack(w) for w in record.can_wait],
        "expert_path": record.expert_path.ravel().tolist(),
        **record.outcome_fields(),
    }


def parquet_bytes(records: Sequence[ScenarioRecord]) -> bytes:
    """One Parquet file (zstd, one row per scenario) holding ``records`` in order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _arrow_schema()
    rows = [_row(r) for r in records]
    table = pa.Table.from_pylist(rows, schema=schema)
    sink = pa.BufferOutputStream()
    scalar_columns = [n for n, (t, _) in SCHEMA.items() if not t.startswith("list")
                      and n != "config_json"]
    pq.write_table(table, sink, compression="zstd", write_statistics=scalar_columns,
                   row_group_size=64)
    return sink.getvalue().to_pybytes()


def _record_from_row(row: dict, where: str) -> ScenarioRecord:
    counts = [int(n) for n in row["step_counts"]]
    k = len(counts)
    pairs = list(zip(row["pair_a"], row["pair_b"], strict=True))
    arrays: dict[str, np.ndarray] = {}
    for (a, b), rows_, cols, packed in zip(pairs, row["matrix_rows"], row["matrix_cols"],
                                           row["matrix_packed"], strict=True):
        arrays[f"collision_{a}_{b}"] = _unpack(packed, (int(rows_), int(cols)))
    for r, packed in enumerate(row["can_wait_packed"]):
        arrays[f"can_wait_{r}"] = _unpack(packed, (counts[r],))
    path = np.asarray(row["expert_path"], dtype=np.int32)
    if path.size % max(k, 1):
        raise DatasetFileError(f"{where}: expert_path length {path.size} is not a multiple of "
                               f"k = {k}")
    arrays["expert_path"] = path.reshape(-1, k)
    meta = {key: row[key] for key in (
        "scenario_id", "index", "config_json", "makespan_steps", "weighted_cost",
        "sequential_makespan_steps", "sequential_free", "diagonal_makespan_steps",
        "diagonal_free", "between_steps_safe")}
    meta.update(record_version=1, step_counts=counts,
                pairs=[[int(a), int(b)] for a, b in pairs])
    arrays["meta_json"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    return scenario_record_from_arrays(arrays, where)


def read_parquet_shard(path: str | Path) -> list[ScenarioRecord]:
    """Records of one Parquet shard, in order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetFileError(f"{path}: not a readable Parquet shard ({exc})") from None
    missing = [c for c in SCHEMA if c not in table.column_names]
    if missing:
        raise DatasetFileError(f"{path}: missing column(s) {missing}")
    return [_record_from_row(row, f"{path} row {i}") for i, row in enumerate(table.to_pylist())]


# ---------------------------------------------------------------------------------------------
# HDF5
# ---------------------------------------------------------------------------------------------
_H5_SCALARS = ("index", "part", "n_robots", "config_json", "dt_s", "makespan_steps",
               "weighted_cost", "sequential_makespan_steps", "sequential_free",
               "diagonal_makespan_steps", "diagonal_free")


def hdf5_bytes(records: Sequence[ScenarioRecord]) -> bytes:
    """One HDF5 file: ``/scenarios/<scenario_id>`` groups in order, bool matrices gzip'd."""
    import h5py

    buf = io.BytesIO()
    dataset_options = {"compression": "gzip", "compression_opts": 4, "shuffle": True,
                       "track_times": False}
    with h5py.File(buf, "w", libver=("earliest", "v110"), track_order=True) as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.create_dataset("scenario_ids", data=np.array([r.scenario_id for r in records],
                                                       dtype="S64"), track_times=False)
        top = f.create_group("scenarios", track_order=True)
        for record in records:
            g = top.create_group(record.scenario_id, track_order=True)
            row = _row(record)
            g.attrs["scenario_id"] = record.scenario_id
            for key in _H5_SCALARS:
                g.attrs[key] = row[key]
            g.create_dataset("step_counts", data=np.asarray(record.step_counts, np.int32),
                             track_times=False)
            g.create_dataset("pairs", data=np.asarray(record.pairs, np.int8).reshape(-1, 2),
                             track_times=False)
            g.create_dataset("between_steps_safe",
                             data=np.asarray(record.between_steps_safe, np.bool_),
                             track_times=False)
            g.create_dataset("collision_fraction",
                             data=np.asarray(record.collision_fractions, np.float64),
                             track_times=False)
            for (a, b), m in zip(record.pairs, record.matrices, strict=True):
                g.create_dataset(f"collision_{a}_{b}", data=m, chunks=True, **dataset_options)
            for r, w in enumerate(record.can_wait):
                g.create_dataset(f"can_wait_{r}", data=w, **dataset_options)
            g.create_dataset("expert_path", data=record.expert_path, **dataset_options)
    return buf.getvalue()


def read_hdf5_shard(path: str | Path) -> list[ScenarioRecord]:
    """Records of one HDF5 shard, in order."""
    import h5py

    out = []
    try:
        with h5py.File(path, "r") as f:
            ids = [s.decode() for s in f["scenario_ids"][()]]
            for i, sid in enumerate(ids):
                g = f["scenarios"][sid]
                counts = [int(n) for n in g["step_counts"][()]]
                pairs = [tuple(int(x) for x in p) for p in g["pairs"][()]]
                arrays = {name: g[name][()] for name in g if name.startswith(
                    ("collision_", "can_wait_", "expert_path")) and name != "collision_fraction"}
                meta = {key: g.attrs[key] for key in _H5_SCALARS}
                meta = {key: (v.item() if hasattr(v, "item") else v) for key, v in meta.items()}
                meta.update(record_version=1, scenario_id=sid, step_counts=counts,
                            pairs=[list(p) for p in pairs],
                            between_steps_safe=[bool(x) for x in g["between_steps_safe"][()]])
                arrays["meta_json"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
                out.append(scenario_record_from_arrays(arrays, f"{path} scenario {i} ({sid})"))
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetFileError(f"{path}: not a readable HDF5 shard ({exc})") from None
    return out


# ---------------------------------------------------------------------------------------------
# shards, manifest, verification
# ---------------------------------------------------------------------------------------------
def _inside(out_dir: str | Path, relative: str) -> Path:
    try:
        return safe_join(out_dir, relative)
    except InputFileError:
        raise DatasetFileError(f"{Path(out_dir) / MANIFEST}: shard path {relative!r} escapes "
                               "the dataset folder; the manifest is not trustworthy") from None


def write_shard(records: Sequence[ScenarioRecord], out_dir: str | Path, shard_index: int,
                fmt: str) -> ShardInfo:
    """Write one shard of ``records`` atomically under ``out_dir``; returns its manifest entry."""
    if fmt not in SUFFIX:
        raise ExportConfigError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    rel = shard_name(shard_index, fmt)
    data = parquet_bytes(records) if fmt == "parquet" else hdf5_bytes(records)
    path = atomic_write_bytes(_inside(out_dir, rel), data)
    return ShardInfo(rel, fmt, len(records), len(data), sha256_file(path),
                     tuple(r.scenario_id for r in records))


def read_shard(path: str | Path) -> list[ScenarioRecord]:
    """Records of a shard (format from the suffix)."""
    path = Path(path)
    if path.suffix == SUFFIX["parquet"]:
        return read_parquet_shard(path)
    if path.suffix == SUFFIX["hdf5"]:
        return read_hdf5_shard(path)
    raise DatasetFileError(f"{path}: unknown shard suffix (expected .parquet or .h5)")


def schema_json() -> dict:
    """The schema as stored in the manifest: column -> {type, description}."""
    return {name: {"type": t, "description": d} for name, (t, d) in SCHEMA.items()}


def write_manifest(out_dir: str | Path, manifest: dict) -> Path:
    """Write ``manifest.json`` (sorted keys, atomically)."""
    return atomic_write_json(Path(out_dir) / MANIFEST, manifest)


def load_manifest(out_dir: str | Path) -> dict:
    """Read and check ``manifest.json`` of a dataset folder."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        raise DatasetFileError(f"{path}: no dataset manifest here; run `sim export` first")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise DatasetFileError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise DatasetFileError(f"{path}: not a {FORMAT_NAME} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetFileError(f"{path}: format version {manifest.get('format_version')} "
                               f"is not {FORMAT_VERSION}")
    _check_manifest_shape(manifest, path)
    return manifest


def _check_manifest_shape(manifest: dict, path: Path) -> None:
    """The fields readers index, with their types: a malformed manifest is one clear error,
    not a KeyError or TypeError deep inside a reader."""
    def bad(what: str) -> DatasetFileError:
        return DatasetFileError(f"{path}: malformed manifest: {what}; re-run `sim export` "
                                "to rewrite it")

    formats = manifest.get("formats")
    if not isinstance(formats, list) or not formats or not all(isinstance(f, str)
                                                              for f in formats):
        raise bad("'formats' must be a non-empty list of format names")
    counts = manifest.get("counts")
    if not isinstance(counts, dict) or not isinstance(counts.get("scenarios"), int):
        raise bad("'counts.scenarios' must be an integer")
    shards = manifest.get("shards")
    if not isinstance(shards, list):
        raise bad("'shards' must be a list")
    for k, entry in enumerate(shards):
        if not (isinstance(entry, dict) and isinstance(entry.get("path"), str)
                and isinstance(entry.get("format"), str)
                and isinstance(entry.get("sha256"), str)
                and isinstance(entry.get("bytes"), int)
                and not isinstance(entry.get("bytes"), bool)):
            raise bad(f"shards[{k}] needs 'path', 'format', 'sha256' (strings) and 'bytes' "
                      "(an integer)")
    minari = manifest.get("minari")
    if minari is not None and not (isinstance(minari, dict)
                                   and isinstance(minari.get("datasets", {}), dict)):
        raise bad("'minari.datasets' must be an object")


def verify_dataset(out_dir: str | Path) -> dict:
    """Check every shard listed in the manifest by size and sha256; returns the manifest.

    Raises :class:`CorruptShardError` naming the shard, the expected and the found checksum.
    """
    manifest = load_manifest(out_dir)
    for entry in manifest.get("shards", []):
        path = _inside(out_dir, entry["path"])
        if not path.is_file():
            raise CorruptShardError(f"{path}: shard listed in the manifest is missing; re-run "
                                    "`sim export` with the same arguments to rebuild it")
        size = path.stat().st_size
        digest = sha256_file(path)
        if size != entry["bytes"] or digest != entry["sha256"]:
            raise CorruptShardError(
                f"{path}: corrupt shard: sha256 {digest[:16]}... ({size} bytes) does not match "
                f"the manifest's {entry['sha256'][:16]}... ({entry['bytes']} bytes); re-run "
                "`sim export` with the same arguments to rebuild it"
            )
    return manifest


def iter_dataset(out_dir: str | Path, fmt: str | None = None,
                 verify: bool = True) -> Iterator[ScenarioRecord]:
    """Every record of a dataset in index order (shards of ``fmt``, default the first format)."""
    manifest = verify_dataset(out_dir) if verify else load_manifest(out_dir)
    fmt = fmt or manifest["formats"][0]
    if fmt not in manifest["formats"]:
        raise DatasetFileError(f"{out_dir}: no {fmt} shards (has {manifest['formats']})")
    for entry in manifest["shards"]:
        if entry["format"] == fmt:
            yield from read_shard(_inside(out_dir, entry["path"]))
