"""Hostile and careless inputs: each is refused with its exit status and one clear line.

Every case asserts the exit status, a single-line message without a traceback, and that
nothing was written outside the temporary directory (nor copied into an output). The run
directory cases work on copies of one small real run whose units are named ``left`` and
``right`` and whose cell file is the run directory's own ``cell.toml``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from robots import preset_cell
from robots.cell_toml import cell_to_dict, save_cell_toml
from robots.files import run_dir_lock, sha256_file
from sim.cli import main

BRISK = ["--quiet", "--executor", "serial", "--job", "courses_per_unit=1",
         "--job", "speed_mps=1.5", "--job", "approach_speed_mps=1.0",
         "--job", "accel_mps2=3.0", "--job", "approach_accel_mps2=3.0",
         "--job", "approach_height_m=0.01", "--job", "end=stay",
         "--part", "wingcover", "--job", "boundary_margin_m=0.3"]
USER_CELL_HEADER = b"# my own cell, hand-written: sim must never rewrite this file\n"
PLANTED = b"PLANTED-SECRET-7f3a9c-NOT-A-MESH"


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    return err


def _generate(out: Path, *extra: str) -> int:
    return main(["generate", "--cell", str(out / "cell.toml"), "--out", str(out),
                 "--no-record", *BRISK, *extra])


@pytest.fixture(scope="module")
def named_run(tmp_path_factory) -> Path:
    """A small real run of a cell whose units are ``left`` and ``right``, generated under
    umask 022 from the user's own ``D/cell.toml`` into ``D``."""
    out = tmp_path_factory.mktemp("hostile") / "named"
    out.mkdir()
    cell = preset_cell(2)
    cell = dataclasses.replace(cell, name="named", units=tuple(
        dataclasses.replace(u, name=n) for u, n in zip(cell.units, ("left", "right"))))
    save_cell_toml(cell, out / "cell.toml")
    (out / "cell.toml").write_bytes(USER_CELL_HEADER + (out / "cell.toml").read_bytes())
    old = os.umask(0o022)
    try:
        assert _generate(out) == 0
    finally:
        os.umask(old)
    return out


def _copy(run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(run, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


def _rehash(run: Path, rel: str) -> None:
    """Update the manifest's checksum of ``rel``, as an attacker editing both would."""
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["files_sha256"][rel] = sha256_file(run / rel)
    (run / "manifest.json").write_text(json.dumps(manifest))


def test_user_cell_file_kept_and_umask_honoured(named_run):
    """`--cell D/cell.toml --out D` leaves the user's file as it was; files follow the umask."""
    data = (named_run / "cell.toml").read_bytes()
    assert data.startswith(USER_CELL_HEADER)
    for path in named_run.rglob("*"):
        if path.is_file() and path.name != ".lock":
            assert stat.S_IMODE(path.stat().st_mode) == 0o644, path


def test_named_units_record_and_audit_from_a_copied_run(named_run, tmp_path, capsys):
    """Units named left/right work end to end, from a copy of the run directory elsewhere."""
    copy = _copy(named_run, tmp_path)
    urdf = (copy / "robots/robot0.urdf").read_text()
    assert str(named_run) not in urdf and 'filename="/' not in urdf  # relative mesh paths
    assert main(["record", str(copy)]) == 0, capsys.readouterr().err
    assert (copy / "recordings" / "scheduled.rrd").is_file()
    assert main(["audit", str(copy), "--samples", "6"]) == 0, capsys.readouterr().err


def test_unit_name_with_a_path_is_refused(tmp_path, capsys):
    """A unit named with an absolute path writes nothing outside the run directory."""
    escaped = tmp_path / "elsewhere" / "escaped"
    data = cell_to_dict(preset_cell(2))
    data["units"][0]["name"] = str(escaped)
    import tomli_w

    (tmp_path / "bad.toml").write_text(tomli_w.dumps(data))
    code = main(["generate", "--cell", str(tmp_path / "bad.toml"), "--out",
                 str(tmp_path / "run"), "--no-record", "--quiet"])
    assert code == 2
    assert "is not allowed" in _error_line(capsys)
    assert not (tmp_path / "elsewhere").exists()
    assert not list((tmp_path / "run").rglob("*.urdf"))


def test_mesh_outside_the_run_is_refused_and_not_recorded(named_run, tmp_path, capsys):
    """A URDF mesh pointing at /etc/passwd or a planted file is refused by `sim record`."""
    secret = tmp_path / "secret.stl"
    secret.write_bytes(PLANTED)
    for k, target in enumerate(("/etc/passwd", str(secret))):
        copy = _copy(named_run, tmp_path / f"case{k}")
        urdf = copy / "robots/robot0.urdf"
        text = urdf.read_text()
        first = text.split('filename="')[1].split('"')[0]
        urdf.write_text(text.replace(first, target, 1))
        _rehash(copy, "robots/robot0.urdf")
        code = main(["record", str(copy), "--out", str(copy / "out.rrd")])
        line = _error_line(capsys)
        assert code == 2, line
        assert target in line
        assert not (copy / "out.rrd").exists()
        for rrd in copy.rglob("*.rrd"):
            assert PLANTED not in rrd.read_bytes()


def test_audit_refuses_a_urdf_with_an_extra_root_link(named_run, tmp_path):
    """An extra root link is a one-line error (exit 2), not a PyBullet segfault (exit 139)."""
    copy = _copy(named_run, tmp_path)
    urdf = copy / "robots/robot1.urdf"
    urdf.write_text(urdf.read_text().replace("</robot>", '<link name="stray"/></robot>'))
    _rehash(copy, "robots/robot1.urdf")
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "audit", str(copy), "--samples",
                           "4"], check=False, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    assert proc.returncode == 2, proc.stderr
    assert "one root link" in proc.stderr and "Traceback" not in proc.stderr


def test_tampered_files_are_named_by_every_reader(named_run, tmp_path, capsys):
    """A changed matrix is reported by name by `sim schedule`, `sim record` and `sim audit`."""
    copy = _copy(named_run, tmp_path)
    pair = copy / "collision/pair_0_1.npy"
    m = np.load(pair)
    m[0, 0] = ~m[0, 0]
    np.save(pair, m)
    for argv in (["schedule", str(copy)], ["record", str(copy)], ["audit", str(copy)]):
        assert main(argv) == 2, argv
        line = _error_line(capsys)
        assert "collision/pair_0_1.npy" in line and "sha256" in line, line


def test_resume_after_editing_the_cell_in_place(named_run, tmp_path, capsys):
    """Same command, cell file edited in place: refused (the cell counts by its contents)."""
    copy = _copy(named_run, tmp_path)
    before = sha256_file(copy / "collision/pair_0_1.npy")
    assert _generate(copy) == 0  # unchanged: resumes, the matrix is reused as it was
    assert sha256_file(copy / "collision/pair_0_1.npy") == before
    capsys.readouterr()
    text = (copy / "cell.toml").read_text()
    (copy / "cell.toml").write_text(text.replace("carriage_size_m = [\n    0.9,",
                                                 "carriage_size_m = [\n    0.95,"))
    assert (copy / "cell.toml").read_text() != text
    assert _generate(copy) == 2
    line = _error_line(capsys)
    assert "different config" in line and "cell_sha256" in line


def test_no_manifest_and_another_clearance_recomputes(named_run, tmp_path, capsys):
    """Without manifest.json, a new clearance recomputes the matrix instead of reusing it."""
    copy = _copy(named_run, tmp_path)
    old = np.load(copy / "collision/pair_0_1.npy")
    (copy / "manifest.json").unlink()
    key = json.loads((copy / "checkpoints/pair_0_1/resume.json").read_text())["key"]
    code = _generate(copy, "--clearance", "1.0")
    assert code in (0, 3), capsys.readouterr().err
    new = np.load(copy / "collision/pair_0_1.npy")
    manifest = json.loads((copy / "manifest.json").read_text())
    assert manifest["clearance_m"] == 1.0
    assert manifest["pairs"]["pair_0_1"]["collision_fraction"] == pytest.approx(new.mean())
    assert new.sum() > old.sum() and np.all(new >= old)
    record = json.loads((copy / "checkpoints/pair_0_1/resume.json").read_text())
    assert record["key"] != key == named_run_key(named_run)
    assert record["key"] == manifest["pairs"]["pair_0_1"]["inputs_sha256"]


def named_run_key(run: Path) -> str:
    return json.loads((run / "manifest.json").read_text())["pairs"]["pair_0_1"]["inputs_sha256"]


def test_symlinked_matrix_is_never_reused(named_run, tmp_path, capsys):
    """A finished matrix replaced by a symlink (to an all-free matrix) is refused."""
    copy = _copy(named_run, tmp_path)
    pair = copy / "collision/pair_0_1.npy"
    fake = tmp_path / "free.npy"
    np.save(fake, np.zeros_like(np.load(pair)))
    pair.unlink()
    pair.symlink_to(fake)
    assert _generate(copy) == 2
    assert "symbolic link" in _error_line(capsys)


def test_second_writer_is_refused(named_run, tmp_path, capsys):
    """While one process holds the run directory, a second `sim generate` there is refused."""
    copy = _copy(named_run, tmp_path)
    with run_dir_lock(copy, "test"):
        assert _generate(copy) == 2
        line = _error_line(capsys)
    assert "another process" in line and str(os.getpid()) in line


def test_work_above_the_limit_needs_force(named_run, tmp_path, capsys, monkeypatch):
    """A collision stage estimated above the limit is refused before it starts."""
    copy = _copy(named_run, tmp_path)
    (copy / "manifest.json").unlink()
    (copy / "collision/pair_0_1.npy").unlink()
    monkeypatch.setenv("FIBRESIM_MAX_WORK_S", "0.001")
    assert _generate(copy) == 2
    line = _error_line(capsys)
    assert "--force" in line and "G cells" in line
    assert not (copy / "collision/pair_0_1.npy").exists()


def test_truncated_and_huge_npy_headers_are_refused(tmp_path, capsys):
    """A .npy declaring 10^12 float64, or a 10 GB sparse one, is refused before reading."""
    lying = tmp_path / "lying.npy"
    lying.write_bytes(_npy_header((1_000_000, 1_000_000), "<f8"))
    sparse = tmp_path / "sparse.npy"
    with open(sparse, "wb") as f:
        f.write(_npy_header((100_000, 100_000), "|b1"))
        f.truncate(10 * 10**9 + 128)
    small_truncated = tmp_path / "short.npy"
    small_truncated.write_bytes(_npy_header((1000, 1000), "|b1") + b"\x00" * 10)
    for path, needle in ((lying, "over the limit"), (sparse, "over the limit"),
                         (small_truncated, "truncated")):
        assert main(["schedule", str(path)]) == 2
        assert needle in _error_line(capsys)


def _npy_header(shape, descr) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue()  # the magic string, version and padded header


def test_tiny_npz_declaring_huge_step_counts(tmp_path, capsys):
    """A few hundred bytes declaring 3e9 steps per robot are refused without allocating."""
    path = tmp_path / "space.npz"
    buf = io.BytesIO()
    np.save(buf, np.array([3_000_000_000, 3_000_000_000], dtype=np.int64))
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("step_counts.npy", buf.getvalue())
    assert path.stat().st_size < 400
    assert main(["schedule", str(path)]) == 2
    assert "not backed" in _error_line(capsys)


def test_pickle_payloads_are_refused(tmp_path, capsys):
    """Object arrays (pickle) in .npy and .npz files are refused."""
    np.save(tmp_path / "evil.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    np.savez(tmp_path / "evil.npz", pair_0_1=np.array([{"x": 1}], dtype=object))
    for name in ("evil.npy", "evil.npz"):
        assert main(["schedule", str(tmp_path / name)]) == 2
        assert "pickle" in _error_line(capsys)


def test_malformed_export_manifests(tmp_path, capsys):
    """Export manifests with wrong fields give one line, not a KeyError or TypeError."""
    from sim.export.formats import FORMAT_NAME, FORMAT_VERSION

    base = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "formats": ["parquet"],
            "counts": {"scenarios": 1}, "shards": []}
    for broken in ({"shards": "x"}, {"shards": [{"path": 3}]}, {"counts": None},
                   {"formats": []}, {"shards": [{"path": "a", "format": "parquet",
                                                 "sha256": "0", "bytes": "9"}]}):
        folder = tmp_path / f"ds{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / "manifest.json").write_text(json.dumps({**base, **broken}))
        assert main(["export", "--verify", str(folder)]) == 2, broken
        assert "malformed manifest" in _error_line(capsys)


def test_tiny_rail_speed_is_a_program_error():
    """Ruckig's ValueError on a tiny velocity limit becomes a ProgramError naming the unit."""
    import tempfile

    from jobs import JobConfig
    from jobs.errors import ProgramError
    from jobs.motion import ruckig_transit
    from robots import build_cell

    unit = build_cell(preset_cell(2), tempfile.mkdtemp(dir=os.environ.get("TMPDIR"))).units[0]
    vel = unit.vel_limit.copy()
    vel[0] = 1e-4
    unit = dataclasses.replace(unit, vel_limit=vel)
    q1 = unit.home_q.copy()
    q1[0] += 1.0
    with pytest.raises(ProgramError, match="rail_vel_m_s"):
        ruckig_transit(unit, unit.home_q.copy(), q1, JobConfig())


def test_unwritable_output_is_one_line(tmp_path, capsys):
    """An output folder that cannot be created gives exit 2 and one line."""
    if os.geteuid() == 0:
        out = Path("/sys/kernel/fibresim-test-out")  # refused even to root
    else:
        locked = tmp_path / "ro"
        locked.mkdir()
        locked.chmod(0o500)
        out = locked / "run"
    assert main(["generate", "--out", str(out), "--quiet", "--no-record"]) == 2
    line = _error_line(capsys)
    assert "permission denied" in line or "not permitted" in line, line


def test_training_checkpoint_pair_stays_consistent(tmp_path, capsys):
    """A replay buffer that is not the checkpoint's is refused; a save cut between the
    checkpoint and the replay's rename is recovered on resume."""
    tiny = ["train", "--network", "lean", "--initial-collect-steps", "50", "--eval-interval",
            "20", "--eval-episodes", "3", "--batch-size", "16", "--replay-capacity", "300",
            "--pretrain-steps", "10", "--pretrain-batch", "4", "--checkpoint-interval", "20",
            "--quiet"]
    runs = {}
    for seed in ("1", "2"):
        runs[seed] = tmp_path / f"seed{seed}"
        assert main([*tiny, "--seed", seed, "--iterations", "40", "--out",
                     str(runs[seed])]) == 0
    capsys.readouterr()
    out = runs["1"]
    assert not (out / "replay.next.npz").exists()
    own = sha256_file(out / "replay.npz")
    assert own != sha256_file(runs["2"] / "replay.npz")
    # interrupted after ckpt_last.pt was written, before replay.next.npz was renamed
    (out / "replay.npz").rename(out / "replay.next.npz")
    shutil.copy(runs["2"] / "replay.npz", out / "replay.npz")  # a stale, foreign replay
    # resuming (no iteration left) puts the checkpoint's own replay back in place
    assert main([*tiny, "--seed", "1", "--iterations", "40", "--out", str(out)]) == 0
    assert not (out / "replay.next.npz").exists()
    assert sha256_file(out / "replay.npz") == own
    assert main([*tiny, "--seed", "1", "--iterations", "60", "--out", str(out)]) == 0
    capsys.readouterr()
    shutil.copy(runs["2"] / "replay.npz", out / "replay.npz")
    assert main([*tiny, "--seed", "1", "--iterations", "80", "--out", str(out)]) == 2
    assert "does not belong" in _error_line(capsys)


def test_minari_datasets_are_built_aside_and_renamed(tmp_path):
    """Writing Minari datasets leaves no staging folder and replaces an older dataset whole."""
    from sim.export.minari_export import replace_dir

    target = tmp_path / "minari" / "ns" / "ds-v0"
    target.mkdir(parents=True)
    (target / "old.txt").write_text("old")
    built = tmp_path / "minari" / ".minari-staging-x" / "ns" / "ds-v0"
    built.mkdir(parents=True)
    (built / "new.txt").write_text("new")
    replace_dir(built, target)
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert not list(target.parent.glob(".ds-v0.old-*"))
