"""`sim review --screenshot`: a PNG from rerun's headless viewer, or a clear refusal."""

from __future__ import annotations

import pytest

from sim.cli import main
from sim.recording import record_run
from sim.recording.demo import write_demo_run
from sim.recording.review import ScreenshotUnavailableError, render_screenshot, vulkan_icd_files


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short scheduled recording of a real two-robot run."""
    run_dir = write_demo_run(tmp_path_factory.mktemp("shot") / "demo", n_steps=(14, 12))
    return record_run(run_dir)


def test_without_vulkan_the_refusal_says_what_to_install(recording, tmp_path, monkeypatch,
                                                          capsys):
    """No Vulkan driver: exit status 5 and a message naming mesa-vulkan-drivers, no PNG."""
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no_such_icd.json"))
    assert vulkan_icd_files() == []
    with pytest.raises(ScreenshotUnavailableError, match="mesa-vulkan-drivers"):
        render_screenshot(recording, tmp_path / "shot.png", frame=3)
    out = tmp_path / "cli.png"
    assert main(["review", str(recording), "--screenshot", str(out), "--frame", "3"]) == 5
    assert "no Vulkan driver" in capsys.readouterr().err
    assert not out.exists()


def test_frame_out_of_range_is_named(recording, tmp_path):
    """A frame the recording does not have is refused before any viewer starts."""
    from robots.errors import InputFileError

    with pytest.raises(InputFileError, match="--frame 999"):
        render_screenshot(recording, tmp_path / "shot.png", frame=999)


@pytest.mark.skipif(not vulkan_icd_files(), reason="no Vulkan driver (install "
                    "mesa-vulkan-drivers for Mesa's software rasteriser)")
def test_screenshot_is_a_png_of_the_viewer(recording, tmp_path):
    """With a Vulkan driver (GPU or lavapipe), the headless viewer writes a 1920x1080 PNG."""
    out = render_screenshot(recording, tmp_path / "shot.png", frame=5)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert (width, height) == (1920, 1080)
