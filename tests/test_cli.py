"""The command line: scene files and the demo."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from montecarlo import scan
from montecarlo.__main__ import main
from montecarlo.scenefile import load_scene_file

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "small_scene.toml"


def test_example_scene_file_runs(tmp_path, capsys):
    assert main(["run", str(EXAMPLE), "--out", str(tmp_path)]) == 0
    with xr.open_dataset(tmp_path / "small_scene.nc") as f:
        ds = f.load()
    assert ds.density.dims == ("temperature", "tap")
    np.testing.assert_array_equal(ds.temperature.values, [0.8, 1.6])
    assert ds.sizes["tap"] == 30 and int(ds.tap[-1]) == 20000
    assert (tmp_path / "small_scene.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "final state after 20000 taps" in printed and "1.6" in printed
    # Compaction: denser after 2e4 taps than at the loose start, at both amplitudes.
    assert (ds.density.isel(tap=-1) > ds.density.isel(tap=0)).all()


def test_scene_file_fields(tmp_path):
    scene, options = load_scene_file(EXAMPLE)
    assert scene.walkers == 2000 and scene.landscape.boundary == "periodic"
    assert scene.protocol.steps_per_tap == 2 and options["grid"] == {"temperature": [0.8, 1.6]}


@pytest.mark.parametrize(
    "text, words",
    [
        ("walkers = 10\nwalkres = 3\n[landscape]\ngenerator='sinai'\nn_sites=10\n[protocol]\ntemperature=1.0\ntaps=5\n",
         "unknown keys \\['walkres'\\]"),
        ("walkers = 10\n[landscape]\ngenerator='perlin'\n[protocol]\ntemperature=1.0\ntaps=5\n",
         "generator must be one of"),
        ("walkers = 10\n[landscape]\ngenerator='sinai'\nn_sites=10\n[protocol]\ntemperature=-1.0\ntaps=5\n",
         "temperature must be > 0"),
        ("walkers = 10\n[landscape]\ngenerator='sinai'\nn_sites=10\nsteps=2\n[protocol]\ntemperature=1.0\ntaps=5\n",
         "unexpected keyword argument 'steps'"),
        ("walkers = 10\n[landscape]\ngenerator='sinai'\nn_sites=10\n", "a \\[protocol\\] table is required"),
    ],
)
def test_bad_scene_files(tmp_path, text, words, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=words):
        load_scene_file(path)
    assert main(["run", str(path), "--out", str(tmp_path)]) == 2
    assert "error:" in capsys.readouterr().err


def test_landscape_from_file(tmp_path):
    np.save(tmp_path / "v.npy", np.array([0.0, 1.0, 0.5, 2.0]))
    (tmp_path / "s.toml").write_text(
        "walkers = 50\nseed = 1\n[landscape]\nfile = 'v.npy'\nboundary = 'periodic'\n"
        "[protocol]\nkind = 'tapping'\ntemperature = 1.0\ntaps = 10\n"
    )
    scene, _ = load_scene_file(tmp_path / "s.toml")
    assert scene.landscape.n_sites == 4 and scene.landscape.boundary == "periodic"


@pytest.mark.slow
def test_demo(tmp_path):
    """The full main job (about 15 s on 2 cores)."""
    assert main(["demo", "--out", str(tmp_path)]) == 0
    ds = xr.open_dataset(tmp_path / "compaction.nc")
    assert ds.sizes["temperature"] >= 3 and int(ds.tap[-1]) >= 10**5
    assert (tmp_path / "compaction.png").exists()


def test_scan_command_resumes_from_its_store(tmp_path, capsys):
    args = ["scan", str(EXAMPLE), "--grid", "steps_per_tap=1,2", "--workers", "1",
            "--store", str(tmp_path / "s.nc"), "--out", str(tmp_path)]
    assert main(args) == 0
    with xr.open_dataset(tmp_path / "small_scene_scan.nc") as f:
        ds = f.load()
    assert ds.density.dims == ("temperature", "steps_per_tap", "tap")
    assert len(list((tmp_path / "s.nc.parts").glob("*.nc"))) == 4
    assert main(args) == 0  # everything stored: nothing to compute, same result
    with xr.open_dataset(tmp_path / "small_scene_scan.nc") as f:
        xr.testing.assert_identical(ds, f.load())
    assert main(["scan", str(EXAMPLE), "--grid", "steps_per_tap=a", "--out", str(tmp_path)]) == 2
    assert "--grid steps_per_tap needs numbers" in capsys.readouterr().err


def test_command_line_scene_file_and_python_scan_the_same_points(tmp_path):
    """`--grid temperature=1,2` and `temperature = [1, 2]` in a file give ints; they are
    the same temperatures as Python's [1.0, 2.0], bit for bit."""
    body = ("walkers = 200\nsamples = 10\nseed = 5\n[landscape]\ngenerator = 'sinai'\nn_sites = 300\nseed = 2\n"
            "[protocol]\ntaps = 100\ntemperature = ")
    (tmp_path / "one.toml").write_text(body + "1\n")
    (tmp_path / "list.toml").write_text(body + "[1, 2]\n")
    scene, _ = load_scene_file(tmp_path / "one.toml")
    python = scan(scene, temperature=[1.0, 2.0], workers=1, progress=False)
    assert main(["scan", str(tmp_path / "one.toml"), "--grid", "temperature=1,2", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    assert main(["run", str(tmp_path / "list.toml"), "--out", str(tmp_path)]) == 0
    for written in ("one_scan.nc", "list.nc"):
        with xr.open_dataset(tmp_path / written) as f:
            xr.testing.assert_identical(f.load(), python)
