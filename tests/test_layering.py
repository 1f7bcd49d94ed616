"""The boundaries of the design: which packages may import the heavy libraries."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

CSC = Path(__file__).resolve().parents[1] / "csc"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_only_bags_imports_rosbags_and_av() -> None:
    for path in CSC.rglob("*.py"):
        if path.is_relative_to(CSC / "bags"):
            continue
        assert not _imports(path) & {"rosbags", "av"}, path


def test_only_detect_imports_torch() -> None:
    for path in CSC.rglob("*.py"):
        if (CSC / "detect") in path.parents:
            continue
        assert "torch" not in _imports(path), path


def test_no_pickle_anywhere() -> None:
    for path in CSC.rglob("*.py"):
        assert not _imports(path) & {"pickle", "dill", "cloudpickle"}, path


def test_cli_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys, csc.cli; "
        "heavy = {'torch', 'rosbags', 'av', 'matplotlib', 'cv2'} & set(sys.modules); "
        "print(sorted(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
