"""The command line: scene files and the demo."""

import os
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from montecarlo import scan
from montecarlo.__main__ import main
from montecarlo.plotting import NU_MEANING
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
def test_demo(tmp_path, capsys):
    """The full main job (about 15 s on 2 cores)."""
    assert main(["demo", "--out", str(tmp_path)]) == 0
    ds = xr.open_dataset(tmp_path / "compaction.nc")
    assert ds.sizes["temperature"] >= 3 and int(ds.tap[-1]) >= 10**5
    assert (tmp_path / "compaction.png").exists()
    assert "density nu: 0 = loosest" in capsys.readouterr().out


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


TINY = ("walkers = 50\nsamples = 5\nseed = 1\n[landscape]\ngenerator = 'sinai'\nn_sites = 50\nseed = 2\n"
        "[protocol]\ntaps = 20\ntemperature = 1.0\n")


def _tiny_scene(tmp_path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def _full_disk(path):
    """A writer that starts the file, then fails as a full disk does."""
    with open(path, "wb") as fh:
        fh.write(b"half a file")
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("command, written", [("demo", "compaction"), ("run", "tiny"), ("scan", "tiny_scan")])
@pytest.mark.parametrize("writer, suffix", [("netcdf", ".nc"), ("figure", ".png")])
def test_failed_rewrite_keeps_the_earlier_file(tmp_path, monkeypatch, capsys, command, written, writer, suffix):
    import matplotlib.figure

    import montecarlo.__main__ as cli

    scene = _tiny_scene(tmp_path)
    monkeypatch.setattr(cli, "DEFAULT_SCENE", scene)  # the demo on a tiny scene: seconds, not minutes
    out = tmp_path / "out"
    out.mkdir()
    final = out / (written + suffix)
    final.write_bytes(b"the earlier good file")
    if writer == "netcdf":
        monkeypatch.setattr(xr.Dataset, "to_netcdf", lambda self, path, *a, **k: _full_disk(path))
    else:
        monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, path, *a, **k: _full_disk(path))
    args = {"demo": ["demo"], "run": ["run", str(scene)],
            "scan": ["scan", str(scene), "--grid", "temperature=1,2", "--workers", "1"]}[command]
    assert main(args + ["--out", str(out)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert final.read_bytes() == b"the earlier good file"
    assert {p.name for p in out.iterdir()} <= {final.name, f"{written}.nc"}  # no temp file left


def test_outputs_are_complete_after_a_rewrite(tmp_path):
    scene = _tiny_scene(tmp_path)
    for _ in range(2):  # the second run replaces the first one's files
        assert main(["run", str(scene), "--out", str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["tiny.nc", "tiny.png"]
    with xr.open_dataset(tmp_path / "out" / "tiny.nc") as f:
        assert int(f.tap[-1]) == 20


def _refuse_work(*args, **kwargs):
    pytest.fail("the computation started before the output paths were checked")


def _unusable(tmp_path, kind, monkeypatch):
    (tmp_path / "a_file").write_text("x")
    if kind == "file":
        return tmp_path / "a_file"
    if kind == "under_a_file":
        return tmp_path / "a_file" / "sub"
    if kind == "folder":
        (tmp_path / "a_folder").mkdir()
        return tmp_path / "a_folder"
    # "refused": a folder where creating a file fails (permission bits alone do not stop root).
    import tempfile

    refused, create = tmp_path / "read_only", tempfile.TemporaryFile

    def refuse(*args, dir=None, **kwargs):
        if dir is not None and Path(dir) == refused:
            raise PermissionError(13, "Permission denied")
        return create(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    return refused


@pytest.mark.parametrize("kind", ["file", "under_a_file", "refused"])
@pytest.mark.parametrize("command", ["demo", "run", "scan"])
def test_unusable_out_is_refused_before_any_work(tmp_path, monkeypatch, capsys, command, kind):
    import montecarlo.engines
    import montecarlo.scans

    monkeypatch.setattr(montecarlo.engines, "run", _refuse_work)
    monkeypatch.setattr(montecarlo.scans, "scan", _refuse_work)
    scene = _tiny_scene(tmp_path)
    out = _unusable(tmp_path, kind, monkeypatch)
    args = {"demo": ["demo"], "run": ["run", str(scene)], "scan": ["scan", str(scene), "--grid", "temperature=1,2"]}
    assert main(args[command] + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: --out") and str(out) in err[0]


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes in read-only folders")
def test_read_only_out_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import montecarlo.engines

    monkeypatch.setattr(montecarlo.engines, "run", _refuse_work)
    out = tmp_path / "read_only"
    out.mkdir(mode=0o500)
    assert main(["run", str(_tiny_scene(tmp_path)), "--out", str(out)]) == 2
    assert str(out) in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["folder", "under_a_file", "refused"])
def test_unusable_store_is_refused_before_any_work(tmp_path, monkeypatch, capsys, kind):
    import montecarlo.scans

    monkeypatch.setattr(montecarlo.scans, "scan", _refuse_work)
    out = tmp_path / "out"
    out.mkdir()
    store = _unusable(tmp_path, kind, monkeypatch)
    if kind == "refused":
        store = store / "s.nc"
    args = ["scan", str(_tiny_scene(tmp_path)), "--grid", "temperature=1,2", "--store", str(store), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: --store") and str(store) in err[0]


SCENE_BODY = "walkers = 10\n[landscape]\ngenerator = 'sinai'\nn_sites = 10\n[protocol]\ntaps = 5\n"


@pytest.mark.parametrize(
    "text, error, words",
    [
        (SCENE_BODY + "temperature = []\n", ValueError, r"\[protocol\] temperature must be .* non-empty list.* got \[\]"),
        ("observables = 5\n" + SCENE_BODY + "temperature = 1.0\n", TypeError,
         r"observables must be a name or a list of names, got 5 \(int\)"),
        ("walkers = 10\n[landscape]\nfile = 5\n[protocol]\ntemperature = 1.0\ntaps = 5\n", TypeError,
         r"\[landscape\] file must be a path string, got 5 \(int\)"),
        ("walkers = 10\n[landscape]\nfile = 'text.npy'\n[protocol]\ntemperature = 1.0\ntaps = 5\n", ValueError,
         r"\[landscape\] file .*text\.npy must be a NumPy \.npy file"),
        ("walkers = 10\n[landscape]\nfile = 'missing.npy'\n[protocol]\ntemperature = 1.0\ntaps = 5\n", ValueError,
         r"\[landscape\] file .*missing\.npy: no such file"),
    ],
    ids=["empty-temperatures", "observables-number", "file-number", "text-as-npy", "missing-npy"],
)
def test_bad_scene_values_name_the_field_or_file(tmp_path, capsys, text, error, words):
    (tmp_path / "text.npy").write_text("0.0 1.0 0.5\n")  # a text file under a .npy name
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(error, match=words):
        load_scene_file(path)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")


def test_demo_figure_and_table_say_what_nu_is(tmp_path, monkeypatch, capsys):
    import montecarlo.__main__ as cli

    monkeypatch.setattr(cli, "DEFAULT_SCENE", _tiny_scene(tmp_path))  # the demo's path on a tiny scene
    figures = []
    write = cli._write_figure
    monkeypatch.setattr(cli, "_write_figure", lambda fig, path: figures.append(fig) or write(fig, path))
    assert main(["demo", "--out", str(tmp_path / "out")]) == 0
    (ax,) = figures[0].axes
    assert len([line for line in ax.get_lines() if line.get_gid() == "log_law"]) == 1
    assert [text.get_text() for text in ax.texts] == [NU_MEANING]
    assert cli.NU_LINE in capsys.readouterr().out


@pytest.mark.parametrize("command", [[], ["demo"], ["run"], ["scan"]])
def test_help_reads_cleanly(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(command + ["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text and ":func:" not in text
    if command:
        assert "--out DIR" in text and "output folder" in text


def test_scan_command_takes_booleans_for_the_quench(tmp_path):
    from montecarlo.__main__ import _parse_grid
    assert _parse_grid(["quench=false,True"]) == {"quench": [False, True]}
    assert main(["scan", str(EXAMPLE), "--grid", "quench=false,true", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    with xr.open_dataset(tmp_path / "small_scene_scan.nc") as f:
        assert f.quench.values.tolist() == [False, True]
