"""Every reference to the repository's docs and files resolves inside the repository: a
``docs/NAME.md §N`` (or ``§N.M``, ``§Nx``) names a file in docs/ with that section, that
numbered item or that lettered point; a path into the repository's folders names a file or
folder that exists; the references to documents a clone does not have are gone."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [p for part in ("flightstack", "groundstation", "training", "deploy", "benchmarks",
                          "tests", "docs", "configs")
           for p in (ROOT / part).rglob("*") if p.suffix in (".py", ".md", ".toml")]
SOURCES += [ROOT / "README.md", ROOT / "pyproject.toml"]
REFERENCE = re.compile(r"docs/([a-z0-9-]+\.md) §(\d+)(?:\.(\d+)|([a-z]))?")
"""docs/FILE.md §N, §N.M (a numbered item of section N) or §Nx (point x) of section N."""
REPO_PATH = re.compile(r"(?<![\w./-])((?:flightstack|groundstation|training|deploy|benchmarks"
                       r"|tests|docs|configs)/[\w./-]*\w)")
"""A path into one of the repository's folders, as the code and the docs cite files."""
OTHER_PROJECTS = ("docs/en", "tests/.gitkeep")
"""Paths in other projects' trees that the docs cite (PX4's documentation, MAVSDK-Python's
empty tests folder), not this repository's."""
OUTPUTS = tuple(line.rstrip("/") for line in (ROOT / ".gitignore").read_text().splitlines()
                if REPO_PATH.fullmatch(line.rstrip("/")))
"""Folders the commands write and .gitignore keeps out of a clone (benchmarks/results)."""
GONE = re.compile(r"DESIGN §|STYLE principle|gps_algorithm\.md|reference\.md|\bReference §")
"""How the code once cited documents outside the repository."""


def sections(doc: Path) -> dict[str, str]:
    """Section number -> its text (the lines after its '## N.' heading)."""
    out: dict[str, str] = {}
    current = None
    for line in doc.read_text().splitlines():
        heading = re.match(r"## (\d+)\.", line)
        if heading:
            current = heading.group(1)
            out[current] = ""
        elif current is not None:
            out[current] += line + "\n"
    return out


def test_every_docs_reference_names_a_section_that_exists():
    docs = {p.name: sections(p) for p in (ROOT / "docs").glob("*.md")}
    missing = []
    for path in SOURCES:
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for name, section, item, point in REFERENCE.findall(line):
                where = f"{path.relative_to(ROOT)}:{n}: docs/{name} §{section}"
                body = docs.get(name, {}).get(section)
                if body is None:
                    missing.append(where)
                elif item and not re.search(rf"^{section}\.{item} ", body, re.M):
                    missing.append(f"{where}.{item}")
                elif point and not re.search(rf"^{point}\) ", body, re.M):
                    missing.append(f"{where}{point}")
    assert not missing, "\n".join(missing)


def test_no_reference_to_a_document_outside_the_repository():
    stale = [f"{p.relative_to(ROOT)}:{n}" for p in SOURCES
             for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
             if GONE.search(line) and p.name != "test_doc_references.py"]
    assert not stale, stale


def test_every_repository_path_cited_exists():
    """A file or folder named in the code or the docs is there (a template such as
    docs/results/NAME.json names its pattern's folder, which must exist; an output folder
    that .gitignore keeps out of a clone is written by the command that cites it)."""
    missing = []
    for path in SOURCES:
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for cited in REPO_PATH.findall(line):
                if any(cited == o or cited.startswith(o + "/")
                       for o in OTHER_PROJECTS + OUTPUTS):
                    continue
                parts = cited.split("/")
                kept = [p for p in parts if not re.fullmatch(r"[A-Z]+(\.\w+)?", p)]
                if not (ROOT / "/".join(kept)).exists():
                    missing.append(f"{path.relative_to(ROOT)}:{n}: {cited}")
    assert not missing, "\n".join(missing)
