"""Read a recording back, headless, and summarise what it shows.

Everything comes from the ``.rrd`` itself (rerun's chunk reader), not from the run directory:
the run's scalars sit in the static ``/meta/run`` JSON document, the clearance series in
``/clearance/pair_{a}_{b}``, the collision matrix read along the executed states in
``/collision/pair_{a}_{b}/in_collision`` and the joint values in ``/joints/robot{k}/*``.

A recording *violates* the clearance when, for some robot pair, the collision matrix marks an
executed state (closer than the clearance at the real geometry) or the FCL distance along the
executed states drops below the clearance. ``sim review`` exits with status 4 then.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.errors import FibreSimError, InputFileError

from .record import FORMAT

VIOLATION_EXIT_CODE = 4


class ScreenshotUnavailableError(FibreSimError):
    """No graphics adapter (Vulkan) to render a screenshot with; exit status 5."""

    exit_code = 5


@dataclass(frozen=True)
class RecordingData:
    """What a recording holds: ``meta`` (the run's scalars), ``series`` (entity ->
    ``(frames int64 (E,), values float64 (E,))``) and ``content_sha256`` (a digest of every
    logged value, independent of rerun's row ids and chunking)."""

    path: Path
    meta: dict
    series: dict[str, tuple[np.ndarray, np.ndarray]]
    content_sha256: str
    entities: tuple[str, ...]


def _open_store(path: Path):
    from rerun.chunk import RrdReader

    if not path.is_file():
        raise InputFileError(f"{path}: recording file not found")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            store = reader.stream().collect()
        except (RuntimeError, ValueError, OSError) as exc:
            raise InputFileError(
                f"{path}: not a readable Rerun recording ({str(exc).splitlines()[0]}); "
                "the file is truncated or not an .rrd: record it again with `sim record`"
            ) from None
    if any("no footer" in str(w.message) for w in caught):
        raise InputFileError(
            f"{path}: the recording has no footer, so it is truncated (the writer stopped "
            "before finishing); record it again with `sim record`")
    return store


def load_recording(path: str | Path) -> RecordingData:
    """Read every chunk of a fibresim recording; :class:`InputFileError` on a bad file."""
    path = Path(path)
    store = _open_store(path)
    meta_text = None
    series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    digests = []
    entities = set()
    for chunk in store.stream():
        batch = chunk.to_record_batch()
        entity = chunk.entity_path
        entities.add(entity)
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        digests.append(_chunk_digest(entity, batch, names))
        if entity == "/meta/run" and "TextDocument:text" in names:
            meta_text = batch.column("TextDocument:text").to_pylist()[-1][0]
        if "Scalars:scalars" in names and "frame" in names:
            frames = np.asarray(batch.column("frame").to_numpy(zero_copy_only=False),
                                dtype=np.int64)
            values = np.array([v[0] if v else np.nan
                               for v in batch.column("Scalars:scalars").to_pylist()])
            series.setdefault(entity, []).append((frames, values))
    if meta_text is None:
        raise InputFileError(f"{path}: a Rerun recording, but not one written by `sim record` "
                             "(no /meta/run document)")
    try:
        meta = json.loads(meta_text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}: /meta/run is not valid JSON ({exc})") from None
    if meta.get("format") != FORMAT:
        raise InputFileError(f"{path}: recording format {meta.get('format')!r}, this version "
                             f"reads {FORMAT!r}; record it again with `sim record`")
    merged = {}
    for entity, parts in series.items():
        frames = np.concatenate([f for f, _ in parts])
        values = np.concatenate([v for _, v in parts])
        order = np.argsort(frames, kind="stable")
        merged[entity] = (frames[order], values[order])
    content = hashlib.sha256("\n".join(sorted(digests)).encode()).hexdigest()
    return RecordingData(path, meta, merged, content, tuple(sorted(entities)))


def _chunk_digest(entity: str, batch, names: list[str]) -> str:
    h = hashlib.sha256(entity.encode())
    for name in sorted(names):
        h.update(name.encode())
        column = batch.column(name)
        for buffer in column.buffers():
            if buffer is not None:
                h.update(buffer)
    return h.hexdigest()


def read_joint_values(path: str | Path) -> dict[str, np.ndarray]:
    """Joint values per robot as recorded: ``{"robot{k}": q (F, J)}`` [rad | m], columns in
    the order of the program's ``joint_names``."""
    data = load_recording(path)
    out = {}
    for robot, names in zip(data.meta["robots"], data.meta["joint_names"], strict=True):
        columns = []
        for name in names:
            frames, values = data.series[f"/joints/{robot}/{name}"]
            q = np.full(data.meta["frames"], np.nan)
            q[frames] = values
            columns.append(q)
        out[robot] = np.stack(columns, axis=1)
    return out


def review_recording(path: str | Path) -> dict:
    """Summary of a recording (JSON-ready): robots, frames, duration, minimum clearance per
    pair and its frame, violations, waits per robot, makespan vs sequential."""
    data = load_recording(path)
    meta = data.meta
    clearance_m = float(meta["clearance_m"])
    min_clearance, violations = {}, []
    for pair in meta["pairs"]:
        frames, distance = data.series.get(f"/clearance/pair_{pair}", (np.zeros(0), np.zeros(0)))
        hit_frames, hits = data.series.get(f"/collision/pair_{pair}/in_collision",
                                           (np.zeros(0), np.zeros(0)))
        entry = {"distance_m": None, "frame": None}
        if distance.size:
            i = int(np.argmin(distance))
            entry = {"distance_m": float(distance[i]), "frame": int(frames[i])}
        min_clearance[pair] = entry
        colliding = hit_frames[hits > 0.5]
        below = frames[distance < clearance_m]
        if colliding.size or below.size:
            union = np.union1d(colliding, below)
            violations.append({
                "pair": pair, "frames_in_collision": int(colliding.size),
                "first_frame": int(union.min()), "last_frame": int(union.max()),
                "min_distance_m": entry["distance_m"], "min_frame": entry["frame"],
                "distance_below_clearance_frames": int(below.size)})
    executable = meta.get("executable")
    if executable:  # limit fractions of the executed motion (finite differences at 4 ms)
        for v in executable.get("limit_violations", []):
            if not v.get("inherited"):
                violations.append({"pair": None, "limit": v, "frames_in_collision": 0,
                                   "first_frame": int(v["tick"]), "last_frame": int(v["tick"])})
    frames = int(meta["frames"])
    makespan, sequential = meta.get("makespan_steps"), meta.get("sequential_steps")
    return {
        "file": str(data.path), "file_bytes": data.path.stat().st_size,
        "mode": meta["mode"], "run": meta["run"], "robots": meta["robots"],
        "frames": frames, "duration_s": (frames - 1) * float(meta["dt_s"]),
        "dt_s": float(meta["dt_s"]), "clearance_m": clearance_m,
        "step_counts": meta["step_counts"], "executed_steps": meta["executed_steps"],
        "min_clearance_m": min_clearance, "violations": violations,
        "waits_steps": dict(zip(meta["robots"], meta["waits_steps"], strict=True)),
        "makespan_steps": makespan, "sequential_steps": sequential,
        "speedup_vs_sequential": (sequential / makespan) if makespan else None,
        "executable": executable,
        "content_sha256": data.content_sha256,
    }


def format_review(summary: dict) -> str:
    """The summary as a few human-readable lines."""
    lines = [
        f"{summary['file']}: {summary['mode']} recording of {summary['run']}",
        f"  robots: {', '.join(summary['robots'])}; frames: {summary['frames']} "
        f"({summary['duration_s']:.3f} s at {summary['dt_s'] * 1e3:g} ms)",
    ]
    if summary["makespan_steps"] is not None:
        lines.append(f"  makespan: {summary['makespan_steps']} steps vs sequential "
                     f"{summary['sequential_steps']} steps "
                     f"(x{summary['speedup_vs_sequential']:.2f})")
    lines.append("  waits: " + ", ".join(f"{r} {w} steps"
                                          for r, w in summary["waits_steps"].items()))
    for pair, c in summary["min_clearance_m"].items():
        if c["distance_m"] is None:
            lines.append(f"  pair {pair}: no clearance data")
        else:
            lines.append(f"  pair {pair}: minimum distance {c['distance_m'] * 1e3:.1f} mm at "
                         f"frame {c['frame']} (clearance {summary['clearance_m'] * 1e3:g} mm)")
    ex = summary.get("executable")
    if ex:
        lim = ex["limit_fractions"]
        lines.append(f"  executed motion: {ex['executable_makespan_s']:.3f} s, "
                     f"{ex['interlocks']} interlocks; largest limit fractions vel "
                     f"{lim['vel']:.3f}, acc {lim['acc']:.3f}, jerk {lim['jerk']:.3f}")
        for v in ex.get("limit_violations", []):
            src = "inherited from the program" if v["inherited"] else "added by the timing"
            lines.append(f"  limit: robot {v['robot']} {v['kind']} {v['fraction']:.3f} x at "
                         f"joint {v['joint']}, tick {v['tick']} ({src})")
    if summary["violations"]:
        for v in summary["violations"]:
            if v.get("limit"):
                lines.append(f"  VIOLATION robot {v['limit']['robot']}: {v['limit']['kind']} "
                             f"{v['limit']['fraction']:.3f} x its limit at tick "
                             f"{v['first_frame']}")
                continue
            lines.append(f"  VIOLATION pair {v['pair']}: {v['frames_in_collision']} frames in "
                         f"collision, frames {v['first_frame']}..{v['last_frame']}")
    else:
        lines.append("  no clearance violation")
    return "\n".join(lines)


def render_screenshot(path: str | Path, out_png: str | Path, frame: int,
                      timeout_s: float = 60.0, settle_s: float = 2.0) -> Path:
    """Render ``frame`` of a recording to a PNG with rerun's headless viewer.

    Needs a Vulkan driver (a GPU's, or Mesa's software lavapipe: Debian package
    ``mesa-vulkan-drivers``). Raises :class:`ScreenshotUnavailableError` with what to install
    when none is present, instead of letting the viewer panic.
    """
    path, out_png = Path(path).resolve(), Path(out_png).resolve()
    data = load_recording(path)
    if not 0 <= frame < data.meta["frames"]:
        raise InputFileError(f"--frame {frame}: the recording has frames 0.."
                             f"{data.meta['frames'] - 1}")
    icds = vulkan_icd_files()
    if not icds:
        raise ScreenshotUnavailableError(
            "no Vulkan driver found (no ICD file in /usr/share/vulkan/icd.d, /etc/vulkan/icd.d "
            "or $VK_ICD_FILENAMES), so rerun's viewer cannot render off-screen here. Install "
            "Mesa's software driver (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers`) or "
            "run on a machine with a GPU; the recording itself is fine: open it with "
            f"`rerun {path}`")
    import time

    process, viewer = spawn_loopback_viewer(timeout_s)
    try:
        viewer.open(path.as_uri())
        deadline = time.monotonic() + timeout_s
        while viewer.get_state().loading:  # poll until every chunk has arrived
            if time.monotonic() > deadline:
                raise ScreenshotUnavailableError(f"{path}: the viewer did not load it in "
                                                 f"{timeout_s:g} s")
            time.sleep(0.2)
        viewer.set_time("frame", sequence=int(frame), play_state="paused")
        time.sleep(settle_s)  # let the software rasteriser paint the new time
        out_png.parent.mkdir(parents=True, exist_ok=True)
        viewer.save_screenshot(str(out_png))
    except ScreenshotUnavailableError:
        raise
    except Exception as exc:
        raise ScreenshotUnavailableError(f"the headless viewer failed to render ({exc})") \
            from None
    finally:
        stop_viewer(process)  # our own viewer process: ended here, by its pid
    if not out_png.is_file():
        raise ScreenshotUnavailableError(f"the headless viewer wrote no screenshot to {out_png}")
    return out_png


def spawn_loopback_viewer(timeout_s: float):
    """Start rerun's headless viewer listening on 127.0.0.1 only (``--bind``; the SDK's own
    spawn listens on every interface) and connect to it: ``(process, ViewerClient)``."""
    import os
    import shutil
    import socket
    import subprocess
    import sys
    import tempfile
    import time

    from rerun.experimental import ViewerClient

    try:  # the viewer binary itself (the `rerun` script would run it as a grandchild)
        import rerun_cli

        exe = str(Path(rerun_cli.__file__).with_name("rerun"))
    except ImportError:
        exe = ""
    if not Path(exe).is_file():
        exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [exe, "--headless", "--hide-welcome-screen", "--bind", "127.0.0.1", "--port",
           str(port), "--memory-limit", "75%", "--server-memory-limit", "1GiB"]
    log = tempfile.TemporaryFile()  # a pipe could fill up and stall the viewer
    try:
        process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=log, env={**os.environ, "RERUN_APP_ONLY": "true"})
        process.log = log
    except OSError as exc:
        log.close()
        raise ScreenshotUnavailableError(f"rerun's viewer ({exe}) did not start ({exc})") \
            from None
    deadline = time.monotonic() + timeout_s
    while True:
        if process.poll() is not None:
            log.seek(0)
            err = log.read().decode(errors="replace").strip()
            log.close()
            last = err.splitlines()[-1] if err else f"exit status {process.returncode}"
            raise ScreenshotUnavailableError(f"rerun's headless viewer did not start ({last})")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                break
        except OSError:
            if time.monotonic() > deadline:
                stop_viewer(process)
                raise ScreenshotUnavailableError(
                    f"rerun's headless viewer did not listen on 127.0.0.1:{port} within "
                    f"{timeout_s:g} s") from None
            time.sleep(0.2)
    try:
        return process, ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
    except Exception as exc:  # the viewer reports a missing adapter in many ways
        stop_viewer(process)
        raise ScreenshotUnavailableError(f"rerun's headless viewer did not start ({exc})") \
            from None


def stop_viewer(process) -> None:
    """End the viewer process this module started (it may have quit already)."""
    import subprocess

    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    if not process.log.closed:
        process.log.close()


def vulkan_icd_files() -> list[Path]:
    """Vulkan driver manifests (ICD json files) visible to the loader."""
    import os

    env = os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES")
    if env:
        return [Path(p) for p in env.split(os.pathsep) if Path(p).is_file()]
    found = []
    for folder in ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d"):
        if Path(folder).is_dir():
            found.extend(sorted(Path(folder).glob("*.json")))
    return found
