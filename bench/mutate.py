"""`make mutate`: mutation testing of the pure core with mutmut, a kill rate per module.

The modules whose bugs change results silently (the controller's layers and metrics, the
profile's binning and table, the sanity fit, the time join, the schema checks of the
tables, the box decode and NMS, the classification of clusters) are each mutated by
mutmut 3 and run against the fast unit tests that cover them: `MODULES` below, the one
place that maps a module to its tests. Modules with the same tests share one mutmut run.

Each run works in its own copy of the tree under `.mutate/<run>/` (mutmut's `mutants/`
folder is made there), so the work tree is never touched. The report gives, per module,
the mutants, how many the tests killed, the equivalent ones (`bench/mutants_equivalent.toml`,
reviewed, each with its reason, not counted) and the kill rate, then every survivor with
file:line and the mutation.

Not counted either: mutations inside a `raise` statement (the text of an error message;
whether the error is raised is decided by the condition above it, which is mutated).

    python -m bench.mutate                      # every module (9 minutes on 2 cores)
    python -m bench.mutate csc/sanity/fit.py    # only the runs holding these modules
    python -m bench.mutate --report             # the last results again, without running
"""

from __future__ import annotations

import argparse
import ast
import difflib
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(os.environ.get("CSC_MUTATE_DIR", ".mutate"))  # the runs' copies and results
EQUIVALENT = Path(__file__).with_name("mutants_equivalent.toml")
TARGET_RATE = 0.90

# module -> the unit tests that cover it (files or node ids); the one mapping.
# A module given as "path::f1,f2" is mutated in those functions only.
MODULES: dict[str, tuple[str, ...]] = {
    "csc/controller/proximity.py": (
        "tests/test_controller.py",
        "tests/test_controller_laws.py",
        "tests/test_path_layer.py",
    ),
    "csc/controller/final.py": ("tests/test_controller.py", "tests/test_controller_laws.py"),
    "csc/controller/path.py": (
        "tests/test_controller.py",
        "tests/test_controller_laws.py",
        "tests/test_path_layer.py",
    ),
    "csc/controller/context.py": ("tests/test_controller.py", "tests/test_context_laws.py"),
    "csc/controller/legal.py": ("tests/test_controller.py", "tests/test_context_laws.py"),
    "csc/controller/metrics.py": ("tests/test_metrics_laws.py",),
    "csc/controller/conflict.py": ("tests/test_path_layer.py", "tests/test_conflict_laws.py"),
    "csc/controller/roads.py": ("tests/test_controller.py",),
    "csc/controller/events.py": ("tests/test_events.py", "tests/test_events_laws.py"),
    "csc/controller/safety.py": (
        "tests/test_path_layer.py",
        "tests/test_safety_laws.py",
        "tests/test_events_laws.py",
    ),
    "csc/controller/route.py": ("tests/test_path_layer.py", "tests/test_route_laws.py"),
    "csc/controller/timeline.py": (
        "tests/test_controller.py",
        "tests/test_path_layer.py",
        "tests/test_timeline_laws.py",
    ),
    "csc/profile/binning.py": (
        "tests/test_profile.py",
        "tests/test_controller.py",
        "tests/test_binning_laws.py",
    ),
    "csc/profile/table.py": ("tests/test_profile.py", "tests/test_profile_laws.py"),
    "csc/sanity/fit.py": ("tests/test_fusion_classify.py", "tests/test_sanity_fit_laws.py"),
    "csc/timejoin.py": ("tests/test_profile.py", "tests/test_profile_laws.py"),
    "csc/tables.py::_kind,_usable,_check_schema,validate": ("tests/test_tables_schema.py",),
    # test_detect.py's other tests run the model (seconds each): only its NMS test here
    "csc/detect/decode.py": (
        "tests/test_detect.py::test_nms_drops_overlaps_keeps_order",
        "tests/test_decode_laws.py",
    ),
    "csc/fusion/classify.py": ("tests/test_fusion_classify.py", "tests/test_classify_laws.py"),
}

# Tests that are not fast unit tests (end-to-end replays on tables, CLI runs: a second or
# more each, and every mutant they cover would run them): left out of every run.
SLOW = (
    "tests/test_controller.py::test_replay_end_to_end_on_tables",
    "tests/test_controller.py::test_replay_cli_prints_both_layers",
    "tests/test_controller.py::test_replay_cli_errors",
    "tests/test_controller.py::test_replay_drops_matches_the_sanity_check_rejects",
    "tests/test_profile.py::test_cli_profile_and_segments_show",
    "tests/test_profile.py::test_profile_files_from_extracted_drives",
)

# what a run needs besides csc/ (mutmut copies tests/ and pyproject.toml itself)
ALSO_COPY = ("bench", "profiles", "docs", "notebooks", "README.md", "Makefile", "constraints.txt")
COPY_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".mutate", "mutants")

KILLED = {1, 3}  # a test failed; pytest's internal error
TIMEOUT = {24, -24, 152, 255, 36, -9}  # out of CPU time (an endless loop): caught
SURVIVED = {0}
NO_TESTS = {5, 33}  # no mapped test runs the function: a survivor too


@dataclass(frozen=True)
class Scope:
    """One entry of MODULES: the file and, if given, the functions mutated in it."""

    path: str
    functions: tuple[str, ...] = ()

    @classmethod
    def parse(cls, entry: str) -> Scope:
        path, _, names = entry.partition("::")
        return cls(path, tuple(n for n in names.split(",") if n))

    @property
    def dotted(self) -> str:
        return self.path.removesuffix(".py").replace("/", ".")

    def patterns(self) -> list[str]:
        """mutmut's mutant-name globs for this scope."""
        if not self.functions:
            return [f"{self.dotted}.*"]
        return [f"{self.dotted}.x_{f}__mutmut_*" for f in self.functions] + [
            f"{self.dotted}.xǁ*ǁ{f}__mutmut_*" for f in self.functions
        ]


@dataclass
class Mutant:
    """One mutant of a module: where, what, and what the tests said."""

    name: str
    function: str
    line: int
    original: str
    mutated: str
    status: str  # killed | timeout | survived | no tests | message | equivalent | other
    reason: str = ""

    def where(self, module: str) -> str:
        return f"{module}:{self.line}"


@dataclass
class ModuleResult:
    """The mutants of one module."""

    module: str
    mutants: list[Mutant] = field(default_factory=list)

    def count(self, *statuses: str) -> int:
        return sum(m.status in statuses for m in self.mutants)

    @property
    def counted(self) -> int:
        return self.count("killed", "timeout", "survived", "no tests", "other")

    @property
    def caught(self) -> int:
        return self.count("killed", "timeout")

    @property
    def rate(self) -> float:
        return self.caught / self.counted if self.counted else 1.0


def runs(scopes: Iterable[Scope]) -> dict[tuple[str, ...], list[Scope]]:
    """Scopes grouped by their tests: one mutmut run per group."""
    out: dict[tuple[str, ...], list[Scope]] = {}
    for scope in scopes:
        entry = next(e for e in MODULES if Scope.parse(e) == scope)
        out.setdefault(MODULES[entry], []).append(scope)
    return out


def run_name(tests: Sequence[str]) -> str:
    return "+".join(Path(t.split("::")[0]).stem.removeprefix("test_") for t in tests)


def selection(tests: Sequence[str]) -> list[str]:
    """pytest's arguments for a run's tests: the mapped ones, less the slow ones."""
    files = {t.split("::")[0] for t in tests}
    slow = [s for s in SLOW if s.split("::")[0] in files]
    return [*tests, *(a for s in slow for a in ("--deselect", s))]


def _toml_list(items: Iterable[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def prepare(folder: Path, scopes: Sequence[Scope], tests: Sequence[str]) -> None:
    """A fresh copy of the tree in FOLDER with mutmut's settings for this run appended to
    its pyproject.toml."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name in ("csc", "tests", *ALSO_COPY):
        src = Path(name)
        if src.is_dir():
            shutil.copytree(src, folder / name, ignore=COPY_IGNORE)
        elif src.is_file():
            shutil.copy2(src, folder / name)
    settings = f"""
[tool.mutmut]
source_paths = ["csc"]
also_copy = {_toml_list(ALSO_COPY)}
only_mutate = {_toml_list(sorted({s.path for s in scopes}))}
pytest_add_cli_args_test_selection = {_toml_list(selection(tests))}
pytest_add_cli_args = ["-p", "no:cacheprovider", "-q"]
"""
    text = Path("pyproject.toml").read_text()
    if "[tool.mutmut]" in text:
        raise SystemExit("pyproject.toml has a [tool.mutmut] section: bench/mutate.py writes it")
    (folder / "pyproject.toml").write_text(text + settings)


def run_mutmut(folder: Path, scopes: Sequence[Scope], max_children: int) -> int:
    patterns = [p for s in scopes for p in s.patterns()]
    cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *patterns]
    log = folder / "mutmut.log"
    with log.open("w") as out:
        done = subprocess.run(cmd, cwd=folder, stdout=out, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        tail = log.read_text(errors="replace").replace("\r", "\n").splitlines()[-25:]
        print(f"mutmut failed in {folder} (exit {done.returncode}):\n" + "\n".join(tail))
    return done.returncode


def _definitions(source: str) -> dict[str, int]:
    """mutmut's mangled name of every function and method -> the line of its `def`."""
    out: dict[str, int] = {}
    tree = ast.parse(source)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            out[f"x_{node.name}"] = node.lineno
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
                    out[f"xǁ{node.name}ǁ{item.name}"] = item.lineno
    return out


def _raise_lines(source: str) -> set[int]:
    """The lines of every `raise` statement."""
    out: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Raise):
            out.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    return out


def _def_index(lines: Sequence[str]) -> int:
    return next(i for i, s in enumerate(lines) if s.lstrip().startswith(("def ", "async def ")))


def _demangle(mangled: str) -> str:
    return mangled.removeprefix("x_").replace("ǁ", ".").lstrip(".").removeprefix("x.")


def load_equivalent() -> list[dict[str, object]]:
    return list(tomllib.loads(EQUIVALENT.read_text()).get("equivalent", []))


def _key(module: str, function: str, original: str, mutated: str) -> tuple[str, ...]:
    return module, function, " ".join(original.split()), " ".join(mutated.split())


def collect(folder: Path, scope: Scope, equivalent: Sequence[dict[str, object]]) -> ModuleResult:
    """The mutants of SCOPE that mutmut tried in FOLDER, with their status and place."""
    source = Path(scope.path).read_text()
    defs = _definitions(source)
    raising = _raise_lines(source)
    mutants_file = folder / "mutants" / scope.path
    meta = json.loads(Path(f"{mutants_file}.meta").read_text())["exit_code_by_key"]
    spans = json.loads(Path(f"{mutants_file}.spans").read_text())["spans"]
    mutated_lines = mutants_file.read_text().splitlines()
    reviewed = {
        _key(str(e["module"]), str(e["function"]), str(e["original"]), str(e["mutated"])): str(
            e["reason"]
        )
        for e in equivalent
    }
    result = ModuleResult(scope.path)
    prefix = scope.dotted + "."
    for name, code in sorted(meta.items(), key=lambda kv: _order(kv[0])):
        mangled, _, _ = name.removeprefix(prefix).rpartition("__mutmut_")
        function = _demangle(mangled)
        if scope.functions and function.rpartition(".")[2] not in scope.functions:
            continue
        if code is None:
            continue  # not tried in this run (outside the scope's globs)
        orig_span, mut_span = spans[f"{mangled}__mutmut_orig"], spans[name.removeprefix(prefix)]
        orig = mutated_lines[orig_span[0] - 1 : orig_span[1]]
        mut = mutated_lines[mut_span[0] - 1 : mut_span[1]]
        offset, before, after = _first_change(orig, mut)
        line = defs.get(mangled, 0) + offset - _def_index(orig)
        status = _status(code)
        reason = ""
        key = _key(scope.path, function, before, after)
        if key in reviewed:
            status, reason = "equivalent", reviewed[key]
        elif line in raising:
            status, reason = "message", "inside a raise statement"
        result.mutants.append(Mutant(name, function, line, before, after, status, reason))
    return result


def _order(name: str) -> tuple[str, int]:
    base, _, n = name.rpartition("__mutmut_")
    return base, int(n) if n.isdigit() else 0


def _first_change(orig: Sequence[str], mut: Sequence[str]) -> tuple[int, str, str]:
    """The index of the first changed line of the function and the lines before/after.

    The mutant's own `def` line differs only in its name, so it is compared by its body."""
    start = _def_index(orig)
    a, b = list(orig[start + 1 :]), list(mut[_def_index(mut) + 1 :])
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(a=a, b=b, autojunk=False).get_opcodes():
        if tag == "equal":
            continue
        before = " / ".join(s.strip() for s in a[i1:i2]) or "(nothing)"
        after = " / ".join(s.strip() for s in b[j1:j2]) or "(removed)"
        return start + 1 + i1, before, after
    return start, "(def)", "(def)"


def _status(code: int | None) -> str:
    if code in KILLED:
        return "killed"
    if code in TIMEOUT:
        return "timeout"
    if code in SURVIVED:
        return "survived"
    if code in NO_TESTS:
        return "no tests"
    return "other"


def report(results: Sequence[ModuleResult], equivalent: Sequence[dict[str, object]]) -> bool:
    """Print the table and the survivors; true when every module reaches the target."""
    width = max(len(r.module) for r in results)
    print(f"\n{'module':<{width}}  mutants  killed  survived  equivalent  message  kill rate")
    for r in results:
        survived = r.counted - r.caught
        print(
            f"{r.module:<{width}}  {len(r.mutants):>7}  {r.caught:>6}  {survived:>8}  "
            f"{r.count('equivalent'):>10}  {r.count('message'):>7}  {r.rate:>8.1%}"
            + ("" if r.rate >= TARGET_RATE else "  < 90 %")
        )
    total = sum(r.counted for r in results)
    caught = sum(r.caught for r in results)
    rate = caught / total if total else 1.0
    print(f"{'all':<{width}}  {'':>7}  {caught:>6}  {total - caught:>8}  {'':>21}  {rate:>8.1%}")
    for r in results:
        left = [m for m in r.mutants if m.status in ("survived", "no tests", "other")]
        if not left:
            continue
        print(f"\nsurvivors in {r.module}:")
        for m in left:
            note = "" if m.status == "survived" else f" [{m.status}]"
            print(f"  {m.where(r.module)}  {m.function}: {m.original}  ->  {m.mutated}{note}")
    seen = {
        _key(r.module, m.function, m.original, m.mutated)
        for r in results
        for m in r.mutants
        if m.status == "equivalent"
    }
    modules = {r.module for r in results}
    stale = [
        e
        for e in equivalent
        if e["module"] in modules
        and _key(str(e["module"]), str(e["function"]), str(e["original"]), str(e["mutated"]))
        not in seen
    ]
    for e in stale:
        print(f"stale entry in {EQUIVALENT.name}: {e['module']}:{e['line']} {e['original']!r}")
    return all(r.rate >= TARGET_RATE for r in results)


def save(results: Sequence[ModuleResult]) -> None:
    data = {
        r.module: [
            {
                "name": m.name,
                "function": m.function,
                "line": m.line,
                "original": m.original,
                "mutated": m.mutated,
                "status": m.status,
                "reason": m.reason,
            }
            for m in r.mutants
        ]
        for r in results
    }
    previous = {}
    path = ROOT / "results.json"
    if path.is_file():
        previous = json.loads(path.read_text())
    path.write_text(json.dumps(previous | data, indent=1))


def load_saved(scopes: Sequence[Scope]) -> list[ModuleResult]:
    path = ROOT / "results.json"
    saved = json.loads(path.read_text()) if path.is_file() else {}
    out = []
    for scope in scopes:
        if scope.path in saved:
            out.append(ModuleResult(scope.path, [Mutant(**m) for m in saved[scope.path]]))
        else:
            print(f"no saved results for {scope.path}: run python -m bench.mutate {scope.path}")
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.mutate", description=__doc__)
    parser.add_argument("modules", nargs="*", help="only these modules (paths as in MODULES)")
    parser.add_argument("--max-children", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--report", action="store_true", help="print the last results only")
    args = parser.parse_args(argv)
    scopes = [Scope.parse(e) for e in MODULES]
    if args.modules:
        unknown = [m for m in args.modules if m not in {s.path for s in scopes}]
        if unknown:
            parser.error(f"not in MODULES: {', '.join(unknown)}")
        scopes = [s for s in scopes if s.path in args.modules]
    equivalent = load_equivalent()
    if args.report:
        return 0 if report(load_saved(scopes), equivalent) else 1
    ROOT.mkdir(exist_ok=True)
    results: list[ModuleResult] = []
    start = time.perf_counter()
    for tests, group in runs(scopes).items():
        folder = ROOT / run_name(tests)
        t0 = time.perf_counter()
        print(f"mutmut: {', '.join(s.path for s in group)} against {' '.join(tests)}", flush=True)
        prepare(folder, group, tests)
        if run_mutmut(folder, group, args.max_children) != 0:
            return 2
        got = [collect(folder, s, equivalent) for s in group]
        save(got)
        results.extend(got)
        n = sum(len(r.mutants) for r in got)
        print(f"  {n} mutants in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"\nmutation testing took {time.perf_counter() - start:.0f} s")
    return 0 if report(results, equivalent) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
