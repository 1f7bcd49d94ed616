"""The README and the manual are true: every shell command they show runs, and the
reference pages are generated from the code they describe.

Each ```sh block (and each `$ ` line of a ```console block) of README.md and docs/*.md is
run with bash, in order, in one sandbox laid out as the docs assume a user's folder is:

    usyd/Week1_2018-03-22/2018-03-22-10-11-03_Dataset_year.bag (+ -A0.h264)
                         a 48 s synthetic USyd-layout drive over regular, semi-shared and
                         shared stretches of the campus loop
    route.geojson        its road-type zones
    data/                `csc extract usyd/ --out data` of it (and a copy in results/data)

`make TARGET` lines are checked with `make -n TARGET` (the target exists and its recipe
expands): `make test` and `make demo` are what CI and a user run themselves.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from csc.tables import tables_markdown

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
STEM = "2018-03-22-10-11-03_Dataset_year"
README_MAX_BYTES = 12 * 1024


def test_docs_tables_is_generated_from_the_schemas() -> None:
    """docs/tables.md is `python -m csc.tables` (regenerate it after changing a schema)."""
    assert (ROOT / "docs" / "tables.md").read_text(encoding="utf-8") == tables_markdown()


def test_readme_is_the_users_path_in_at_most_12_kb() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.encode()) <= README_MAX_BYTES
    for heading in ("## Set-up", "## The demo", "## Running on your own drives", "## Read more"):
        assert heading in text
    for link in re.findall(r"\]\((docs/[^)#]+)\)", text):
        assert (ROOT / link).is_file(), link


def test_docs_link_to_pages_that_exist() -> None:
    for page in DOCS[1:]:
        for link in re.findall(r"\]\(([a-z_]+\.md)\)", page.read_text(encoding="utf-8")):
            assert (page.parent / link).is_file(), (page.name, link)


def shell_commands(page: Path) -> list[str]:
    """The commands of PAGE's ```sh blocks (one per line) and `$ ` lines of ```console."""
    commands, fence = [], None
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = line[3:].strip() if fence is None else None
            continue
        if fence == "sh" and line.strip() and not line.lstrip().startswith("#"):
            commands.append(line.strip())
        elif fence == "console" and line.startswith("$ "):
            commands.append(line[2:].strip())
    return commands


PAGES = [p for p in DOCS if shell_commands(p)]


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from csc.config import Config
    from csc.extract import extract_drives
    from csc.synth import SynthParams, synthesize

    root = tmp_path_factory.mktemp("docs")
    week = root / "usyd" / "Week1_2018-03-22"
    result = synthesize(week, minutes=0.8, seed=11, params=SynthParams(start_m=180.0, stem=STEM))
    shutil.copyfile(result.segments, root / "route.geojson")
    (done,) = extract_drives([root / "usyd"], out=root / "data", config=Config())
    assert done.status == "done", done.error
    shutil.copytree(root / "data", root / "results" / "data")  # `csc run` finds it extracted
    return root


def run_line(line: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """LINE as bash runs it in CWD, `csc` being this interpreter's, `make` a dry run."""
    line = re.sub(r"^\.venv/bin/", "", line)
    if line.startswith("make "):
        return subprocess.run(
            ["make", "-n", "-C", str(ROOT), *line.split()[1:]],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "CSC_CONFIG"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(
        ["bash", "-c", line], cwd=cwd, env=env, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_shell_command_shown_runs(page: Path, sandbox: Path) -> None:
    for line in shell_commands(page):
        done = run_line(line, sandbox)
        assert done.returncode == 0, f"{page.name}: `{line}` failed:\n{done.stderr[-2000:]}"
