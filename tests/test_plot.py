"""``c3dlazy plot``: images of the requested size, a correct streamed envelope, and a >1 GB
capture plotted in bounded memory."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from clitools import one_line_error, run
from conftest import corpus_path

import c3dlazy
from c3dlazy.sample import SAMPLE_PATH

mpimg = pytest.importorskip("matplotlib.image")


def assert_picture(path: Path, width: int, height: int) -> None:
    img = mpimg.imread(path)
    assert img.shape[:2] == (height, width)
    rgb = img[..., :3].reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 20        # lines and text, not a blank canvas


def test_png_of_the_requested_size_for_a_corpus_file(tmp_path) -> None:
    path = corpus_path("c3d.org/sample_01/Eb015pi.c3d")
    out = tmp_path / "p.png"
    proc = run("plot", path, "-o", out, "--width", "640", "--height", "360",
               "--points", "RFT1", "LFT1", "--analogs", "FZ1")
    assert proc.returncode == 0, proc.err
    assert_picture(out, 640, 360)


def test_svg_and_frame_range(tmp_path) -> None:
    out = tmp_path / "p.svg"
    proc = run("plot", SAMPLE_PATH, "-o", out, "--frames", "20:120", "--width", "500",
               "--height", "300")
    assert proc.returncode == 0, proc.err
    root = ET.parse(out).getroot()
    # matplotlib writes SVG sizes in points: pixels / 100 dpi * 72
    assert root.get("width") == "360pt" and root.get("height") == "216pt"


def test_bad_output_and_label_are_one_line(tmp_path) -> None:
    one_line_error(run("plot", SAMPLE_PATH, "-o", tmp_path / "x.png", "--points", "NOPE"),
                   str(SAMPLE_PATH), "no point labelled")
    bad = run("plot", SAMPLE_PATH, "-o", tmp_path / "x.gif")
    assert bad.returncode == 2 and "png or .svg" in bad.err


def test_envelope_is_the_min_max_of_each_pixel_column() -> None:
    from c3dlazy.plot import overview
    with c3dlazy.open(SAMPLE_PATH) as f:
        pts = np.asarray(f.points)[:, :2].reshape(len(f.points), -1)
        ana = np.asarray(f.analogs)
        ov = overview(f, columns=37, points=["HEAD", "RSHO"], analogs=["SINE"])
    n = len(pts)
    for c in range(37):                         # column c holds samples i with i*37//n == c
        rows = [i for i in range(n) if i * 37 // n == c]
        np.testing.assert_allclose(ov.points.lo[c], np.nanmin(pts[rows], axis=0), rtol=1e-6)
        np.testing.assert_allclose(ov.points.hi[c], np.nanmax(pts[rows], axis=0), rtol=1e-6)
    m = len(ana)
    for c in range(37):
        rows = [i for i in range(m) if i * 37 // m == c]
        assert ov.analogs.lo[c, 0] == pytest.approx(ana[rows, 1].min(), rel=1e-6)
        assert ov.analogs.hi[c, 0] == pytest.approx(ana[rows, 1].max(), rel=1e-6)


P, A, S = 2, 4, 20                  # 352 bytes per frame, float storage
BLOCK = 50_000


def generate_large(path: Path, target_bytes: int) -> int:
    """A real (non-sparse) float capture written by c3dlazy.Writer in bounded memory: one
    50k-frame block of sines, repeated with a drift so that every block differs."""
    frames = -(-target_bytes // ((4 * P + A * S) * 4))
    t = np.arange(BLOCK) / 100.0
    base = (100 * np.sin(t[:, None, None] + np.arange(P)[None, :, None]
                         + np.arange(3))).astype(np.float32)
    wave = np.sin(np.arange(BLOCK * S) / 50.0)[:, None].astype(np.float32) * (1 + np.arange(A))
    with c3dlazy.Writer(path, n_points=P, n_analog=A, analog_samples_per_frame=S,
                        point_rate=100.0) as w:
        for k, lo in enumerate(range(0, frames, BLOCK)):
            m = min(BLOCK, frames - lo)
            w.write_frames(base[:m] + np.float32(k), analogs=wave[: m * S] * (1 + k % 7))
    return frames


CHILD = """
import sys
from c3dlazy.cli import main
import matplotlib
if sys.argv[1] != "idle":
    assert main(sys.argv[1:]) == 0
print(next(int(l.split()[1]) // 1024 for l in open("/proc/self/status")
           if l.startswith("VmHWM:")))
"""


def test_plot_of_a_capture_over_1_gb_in_bounded_memory(tmp_path) -> None:
    big = tmp_path / "big.c3d"
    try:
        frames = generate_large(big, 1100 * 2**20)
        size = big.stat().st_size
        assert size > 2**30
        out = tmp_path / "big.png"

        def peak(*argv: str) -> int:
            res = subprocess.run([sys.executable, "-c", CHILD, *argv], check=True,
                                 capture_output=True, text=True, timeout=900)
            return int(res.stdout.split()[-1])

        idle = peak("idle")
        used = peak("plot", str(big), "-o", str(out), "--width", "900", "--height", "500",
                    "--points", "P001", "P002", "--analogs", "A001", "A004")
        assert_picture(out, 900, 500)
        print(f"\nplot of {size / 2**20:.0f} MiB ({frames} frames): peak RSS {used} MiB, "
              f"idle {idle} MiB")
        assert used - idle < 150, (idle, used)
    finally:
        big.unlink(missing_ok=True)


def test_without_matplotlib_plot_says_so_and_the_rest_works(tmp_path) -> None:
    fake = tmp_path / "fake" / "matplotlib"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'matplotlib'\", name='matplotlib')\n")
    env = {"PYTHONPATH": str(fake.parent)}
    proc = run("plot", SAMPLE_PATH, "-o", tmp_path / "x.png", env=env)
    one_line_error(proc, str(SAMPLE_PATH), "plot needs matplotlib")
    assert not (tmp_path / "x.png").exists()
    assert run("info", SAMPLE_PATH, env=env).returncode == 0
