"""Every reference in the README, the docs and the code's docstrings resolves inside the repository."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("_mesocompaction", "landscape", "montecarlo", "dem_link")
TOP = PACKAGES + ("docs", "scripts", "benchmarks", "tests", "notebooks")
#: A path into the repository, as docs and docstrings write one: a top folder, then a file.
PATH = re.compile(r"(?<![\w./-])((?:%s)/[\w./-]*\w\.(?:md|py|ipynb|nc|toml|png|csv))" % "|".join(TOP))
#: Team material outside the product: a user cannot open it.
OUTSIDE = re.compile(r"DESIGN\.md|REFERENCE\.md|STYLE\.md|\.\./shared|\.\./\.library")
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def documents():
    yield ROOT / "README.md"
    yield from sorted((ROOT / "docs").glob("*.md"))
    for package in PACKAGES + ("scripts", "benchmarks"):
        yield from sorted((ROOT / package).rglob("*.py"))
    yield from sorted((ROOT / "notebooks").glob("*.ipynb"))


DOCUMENTS = [p for p in documents() if "__pycache__" not in p.parts]


@pytest.mark.parametrize("path", DOCUMENTS, ids=[str(p.relative_to(ROOT)) for p in DOCUMENTS])
def test_references_resolve_inside_the_repository(path):
    text = path.read_text(encoding="utf-8")
    outside = sorted(set(OUTSIDE.findall(text)))
    assert not outside, f"{path.name} refers to material outside the repository: {outside}"
    missing = sorted({ref for ref in PATH.findall(text) if not (ROOT / ref).exists()})
    assert not missing, f"{path.name} names files that do not exist: {missing}"
    if path.suffix == ".md":
        links = [link for link in LINK.findall(text) if "://" not in link and not link.startswith("mailto:")]
        broken = sorted({link for link in links if not (path.parent / link).exists()})
        assert not broken, f"{path.name} links to files that do not exist: {broken}"


def test_the_checks_catch_what_they_are_for(tmp_path):
    # the patterns themselves must find a bad reference, or the test above passes vacuously
    assert PATH.findall("see docs/nowhere.md and `scripts/make_datasets.py`") == \
        ["docs/nowhere.md", "scripts/make_datasets.py"]
    assert OUTSIDE.findall("as ../shared/DESIGN.md says") == ["../shared", "DESIGN.md"]
    assert LINK.findall("[glossary](docs/glossary.md#terms) and [web](https://x.org)") == \
        ["docs/glossary.md", "https://x.org"]
