"""The users' journeys in notebooks/ execute without error, in time, with short outputs (small sizes).

Each notebook runs from a fresh kernel in a temporary working directory with
MESOCOMPACTION_QUICK=1 (the sizes CI affords): it must finish within MAX_SECONDS and
no output cell may carry more than MAX_OUTPUT_LINES lines (progress bars stay off).
The notebooks are written by scripts/make_notebooks.py; they must be the ones it writes.
"""

import importlib.util
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXPECTED = ["01_slow_compaction", "02_scans_and_annealing", "03_fitting_data",
            "04_dem_jamming_history", "05_speed_and_accuracy"]
MAX_SECONDS = 120.0
MAX_OUTPUT_LINES = 300


def _output_lines(output):
    if output.get("output_type") == "stream":
        return str(output.get("text", "")).count("\n")
    data = output.get("data", {})
    return str(data.get("text/plain", "")).count("\n")


def test_the_five_journeys_are_there():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED


def test_notebooks_match_their_generator():
    spec = importlib.util.spec_from_file_location("make_notebooks", ROOT / "scripts" / "make_notebooks.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    assert sorted(make.NOTEBOOKS) == EXPECTED
    for name, cells in make.NOTEBOOKS.items():
        stored = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
        assert [c.source for c in stored.cells] == [c.source for c in cells], \
            f"{name}.ipynb differs from scripts/make_notebooks.py: run the script"
        assert all(not c.get("outputs") for c in stored.cells if c.cell_type == "code"), \
            f"{name}.ipynb is stored with outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch, tmp_path):
    monkeypatch.setenv("MESOCOMPACTION_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    seconds = time.perf_counter() - start
    print(f"{path.stem}: {seconds:.1f} s")
    errors = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    long_outputs = [(i, _output_lines(o)) for i, cell in enumerate(nb.cells) if cell.cell_type == "code"
                    for o in cell.get("outputs", []) if _output_lines(o) > MAX_OUTPUT_LINES]
    assert not long_outputs, f"output cells longer than {MAX_OUTPUT_LINES} lines (cell, lines): {long_outputs}"
    assert seconds < MAX_SECONDS, f"{path.stem} took {seconds:.0f} s (limit {MAX_SECONDS:.0f} s)"
