"""The CLI in-process: exit codes and one-line errors, no tracebacks."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
import typer.main
from typer.testing import CliRunner

from csc.cli import app
from csc.config import Config, RoadsConfig
from tests.factory import sample_records, write_bag, write_usyd_drive

runner = CliRunner()


def test_config_dump_prints_loadable_toml(tmp_path: Path) -> None:
    result = runner.invoke(app, ["config", "dump"])
    assert result.exit_code == 0
    path = tmp_path / "csc.toml"
    path.write_text(result.stdout)
    check = runner.invoke(app, ["config", "check", str(path)])
    assert check.exit_code == 0 and "ok" in check.stdout


def test_bad_config_is_one_line_and_exit_1(tmp_path: Path) -> None:
    path = tmp_path / "csc.toml"
    path.write_text("[detector]\nbogus = 1\n")
    result = runner.invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1
    assert result.stderr.strip().count("\n") == 0
    assert "unknown key [detector] bogus" in result.stderr
    assert "Traceback" not in result.output


def test_inspect_lists_layout_and_topics(tmp_path: Path) -> None:
    write_bag(tmp_path / "a", sample_records(0.2), "mcap")
    write_usyd_drive(tmp_path / "usyd", n_frames=3)
    result = runner.invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "layout=ros2-mcap" in result.stdout and "layout=usyd" in result.stdout
    assert "/zio/odometry/rear" in result.stdout
    assert "camera A0: video" in result.stdout


def test_inspect_empty_folder_is_a_clear_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 1
    assert f"csc: error: {tmp_path}: no bags found" in result.stderr


def test_bad_usage_exits_2() -> None:
    assert runner.invoke(app, ["inspect"]).exit_code == 2


def test_console_script_runs_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "truncated.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 10)
    proc = subprocess.run(
        [sys.executable, "-m", "csc", "inspect", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith(f"csc: error: {bad}: cannot open bag")
    assert "Traceback" not in proc.stderr


def test_inspect_reports_a_bad_drive_and_lists_the_rest(tmp_path: Path) -> None:
    write_bag(tmp_path / "good", sample_records(0.2), "ros1")
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 10)
    result = runner.invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 1
    assert "broken.bag: cannot open bag" in result.stderr
    assert "layout=ros1  drive=good" in result.stdout


SECTIONS = {f.name for f in dataclasses.fields(Config)} | {
    f"roads.{f.metadata.get('toml', f.name)}" for f in dataclasses.fields(RoadsConfig)
}
MENTION = re.compile(r"\\?\[([a-z][a-z.-]*)\]( [a-z_]+)?")  # [controller] scale, \[cluster]


def _commands(cmd: click.Command, path: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    yield path
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))


def _command(path: tuple[str, ...]) -> click.Command:
    cmd = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]  # type: ignore[attr-defined]
    return cmd


@pytest.mark.parametrize(
    "path", list(_commands(typer.main.get_command(app))), ids=lambda p: " ".join(("csc", *p))
)
def test_every_help_names_the_config_keys_it_mentions_section_included(
    path: tuple[str, ...],
) -> None:
    cmd = _command(path)
    sources = [cmd.help or "", *(getattr(p, "help", None) or "" for p in cmd.params)]
    mentions = [m for text in sources for m in MENTION.finditer(text)]
    assert {m.group(1) for m in mentions} <= SECTIONS  # else it is markup, or a typo
    result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    shown = " ".join(result.output.split())
    for m in mentions:
        assert m.group(0).lstrip("\\") in shown, f"csc {' '.join(path)} --help"
