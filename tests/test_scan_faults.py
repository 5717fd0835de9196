"""Faults of a scan's store: damaged parts, two scans on one store, a store of another
scan, a store path that cannot be used."""

import re
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import xarray as xr

import landscape
from montecarlo import Scene, Tapping, scans
from montecarlo.scans import scan

SCENE = Scene(landscape=landscape.sinai(300, seed=1), walkers=300,
              protocol=Tapping(temperature=1.0, taps=200), samples=10, seed=17)
GRID = {"temperature": [0.5, 1.0, 1.5, 2.0]}


def parts_of(store: Path) -> list:
    return sorted(store.with_name(store.name + ".parts").glob("*.nc"))


def assert_bit_identical(a: xr.Dataset, b: xr.Dataset):
    xr.testing.assert_identical(a, b)
    for name in a.variables:  # assert_identical compares values, not their bytes
        assert a[name].values.tobytes() == b[name].values.tobytes(), name


def flip_a_density_bit(part: Path):
    """Flip one bit of the first density value, where it lies in the file."""
    with xr.open_dataset(part) as ds:
        density = ds.density.values.tobytes()
    raw = bytearray(part.read_bytes())
    at = raw.find(density)
    assert at >= 0 and raw.find(density, at + 1) < 0, "the density values are not stored once, verbatim"
    raw[at + 2] ^= 0x01  # a low mantissa bit: the value stays plausible
    part.write_bytes(bytes(raw))
    with xr.open_dataset(part) as ds:  # netCDF itself does not notice
        assert ds.density.values.tobytes() != density


@pytest.mark.parametrize("damage", ["flipped bit", "truncated", "garbage"])
def test_a_damaged_part_is_reported_moved_aside_and_recomputed(tmp_path, damage):
    store = tmp_path / "scan.nc"
    fresh = scan(SCENE, workers=1, progress=False, **GRID)
    scan(SCENE, workers=1, store=store, progress=False, **GRID)
    part = parts_of(store)[1]
    if damage == "flipped bit":
        flip_a_density_bit(part)
    elif damage == "truncated":
        part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    else:
        part.write_bytes(b"not a netCDF file\n" * 50)
    damaged = part.read_bytes()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = scan(SCENE, workers=1, store=store, progress=False, **GRID)
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == 1 and str(part) in messages[0] and "recomputed" in messages[0], messages
    assert_bit_identical(ds, fresh)
    assert part.with_name(part.name + ".corrupt").read_bytes() == damaged  # kept aside, for a look
    assert len(parts_of(store)) == 4


HOLDER = textwrap.dedent("""
    import sys, time
    from pathlib import Path

    sys.path.insert(0, sys.argv[3])
    from test_scan_faults import GRID, SCENE
    from montecarlo import scan, scans

    real = scans._compute_point

    def slow(scene, point, engine):
        if point["temperature"] == 1.5:  # two points stored: hold the store until killed
            Path(sys.argv[2]).touch()
            time.sleep(300)
        return real(scene, point, engine)

    scans._compute_point = slow
    scan(SCENE, workers=1, store=sys.argv[1], progress=False, **GRID)
""")


def test_a_store_in_use_is_refused_and_a_killed_holder_does_not_block_a_rerun(tmp_path, monkeypatch):
    store = tmp_path / "scan.nc"
    fresh = scan(SCENE, workers=1, progress=False, **GRID)
    busy = tmp_path / "busy"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(store), str(busy), str(Path(__file__).parent)],
                              stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not busy.exists():
            assert holder.poll() is None, holder.stderr.read()[-2000:]
            assert time.monotonic() < deadline, "the holding scan did not reach its third point"
            time.sleep(0.02)
        with pytest.raises(RuntimeError, match=rf"store {re.escape(str(store))} is in use by process {holder.pid}"):
            scan(SCENE, workers=1, store=store, progress=False, **GRID)
    finally:
        holder.send_signal(signal.SIGKILL)  # as the out-of-memory killer does: no cleanup runs
        holder.wait()
    parts = store.with_name(store.name + ".parts")
    (parts / ".0123456789abcdef01234567.nc.0badf00d.tmp.nc").write_bytes(b"half a part")  # as a kill mid-write leaves
    computed = []
    real = scans._compute_point

    def counting(scene, point, engine):
        computed.append(point["temperature"])
        return real(scene, point, engine)

    monkeypatch.setattr(scans, "_compute_point", counting)
    assert_bit_identical(scan(SCENE, workers=1, store=store, progress=False, **GRID), fresh)
    assert computed == [1.5, 2.0]  # the killed scan's two points were kept
    with xr.open_dataset(store) as back:
        assert_bit_identical(back.load(), fresh)
    assert not list(parts.glob(".*.tmp*"))  # the stale temporary file is gone


@pytest.mark.parametrize("other", [{"scene": SCENE.replace(walkers=301)}, {"engine": "rg"}])
def test_a_store_of_another_scan_is_refused_when_no_point_overlaps(tmp_path, other):
    store = tmp_path / "scan.nc"
    scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0])
    before = {p: p.read_bytes() for p in [store, *parts_of(store)]}
    with pytest.raises(ValueError, match=rf"store {re.escape(str(store))} holds points of a different scan"):
        scan(other.get("scene", SCENE), engine=other.get("engine", "metropolis"), workers=1, store=store,
             progress=False, temperature=[2.0])
    assert {p: p.read_bytes() for p in [store, *parts_of(store)]} == before


def test_parts_without_a_record_of_their_scan_are_refused(tmp_path):
    store = tmp_path / "scan.nc"
    scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0])
    (tmp_path / "scan.nc.parts" / "identity.json").unlink()  # as a store of an older version has none
    with pytest.raises(ValueError, match=r"holds points without a record of their scan .*identity.json is missing"):
        scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0])


def test_a_part_copied_from_another_scan_is_refused(tmp_path):
    other = tmp_path / "other.nc"
    scan(SCENE.replace(walkers=301), workers=1, store=other, progress=False, temperature=[1.0])
    store = tmp_path / "scan.nc"
    scan(SCENE, workers=1, store=store, progress=False, temperature=[2.0])
    (copied,) = parts_of(other)
    (tmp_path / "scan.nc.parts" / copied.name).write_bytes(copied.read_bytes())
    with pytest.raises(ValueError, match=rf"holds points of a different scan \(part {re.escape(str(store))}.parts"):
        scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0])


@pytest.mark.parametrize("case", ["a directory", "under a regular file", "parts are a file", "unwritable folder"])
def test_an_unusable_store_path_is_refused_before_any_point(tmp_path, monkeypatch, case):
    monkeypatch.setattr(scans, "_compute_point", lambda *a: pytest.fail("a point started"))
    store = tmp_path / "scan.nc"
    named = store
    if case == "a directory":
        store.mkdir()
    elif case == "under a regular file":
        named = tmp_path / "results"
        named.write_text("")
        store = named / "scan.nc"
    elif case == "parts are a file":
        named = tmp_path / "scan.nc.parts"
        named.write_text("")
    else:
        named = tmp_path / "read-only"
        named.mkdir(mode=0o500)
        store = named / "scan.nc"
        try:
            (named / "probe").touch()
        except PermissionError:
            pass
        else:
            pytest.skip("this user writes into read-only folders (root, with CAP_DAC_OVERRIDE)")
    with pytest.raises(ValueError, match=re.escape(str(named))):
        scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0, 2.0])
