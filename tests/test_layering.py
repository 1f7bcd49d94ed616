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


def _code_strings(tree: ast.AST) -> list[str]:
    """Every string constant of the code that is not a docstring (bare string statements)."""
    docs = {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
    }
    return [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs
    ]


def _calls(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            names.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_only_csc_tables_names_the_extracted_tables_and_reads_parquet() -> None:
    """The table contract has one owner: no other module spells a table's file name, reads
    a parquet file itself or checks a schema."""
    from csc.tables import EXTRACTED, INCOMPLETE, MANIFEST

    owned = (*EXTRACTED, MANIFEST, INCOMPLETE)
    for path in CSC.rglob("*.py"):
        if path == CSC / "tables.py":
            continue
        tree = ast.parse(path.read_text())
        for text in _code_strings(tree):  # a table's name, alone or at the end of a path
            assert not any(text.split("/")[-1] == name for name in owned), (path, text)
        assert not _calls(tree) & {"read_parquet", "read_schema", "ParquetFile"}, path


def _names(tree: ast.AST, name: str) -> list[ast.AST]:
    """The uses of NAME in TREE: `NAME` and `module.NAME`."""
    return [
        node
        for node in ast.walk(tree)
        if (isinstance(node, ast.Name) and node.id == name)
        or (isinstance(node, ast.Attribute) and node.attr == name)
        or (isinstance(node, ast.alias) and node.name == name)
    ]


def test_only_csc_workspace_reads_and_writes_the_manifest() -> None:
    """The manifest has one owner: no other module names `manifest.json` or `MANIFEST`,
    but csc.tables, which defines the name and removes a stale manifest when it replaces
    a drive's tables (so they are not sealed by it)."""
    from csc.tables import MANIFEST

    for path in CSC.rglob("*.py"):
        if path == CSC / "workspace.py":
            continue
        tree = ast.parse(path.read_text())
        uses = _names(tree, "MANIFEST")
        if path != CSC / "tables.py":
            assert not uses, path
            assert not any(text.split("/")[-1] == MANIFEST for text in _code_strings(tree)), path
            continue
        unlinked = {
            id(node)
            for call in ast.walk(tree)
            if isinstance(call, ast.Call)
            and isinstance(call.func, ast.Attribute)
            and call.func.attr == "unlink"
            for node in ast.walk(call.func.value)
        }
        defined = {
            id(t) for node in ast.walk(tree) if isinstance(node, ast.Assign) for t in node.targets
        }
        assert all(id(u) in unlinked | defined for u in uses), "csc.tables reads the manifest"


def _long_functions(limit: int) -> list[str]:
    found = []
    for path in sorted(CSC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > limit:
                    found.append(
                        f"{path.relative_to(CSC.parent)}:{node.lineno} {node.name} ({lines})"
                    )
    return found


def test_no_function_in_csc_is_over_80_lines() -> None:
    assert _long_functions(80) == []
