"""The one-way import rule of DESIGN.md, read from every module's import statements.

Every import counts, including those inside functions: a lower layer never
reaches up. torch is for ``quality`` (and the layers above it that use it only
through their own code paths is not allowed either: only ``quality`` and
``benchmarks``); rerun is for ``benchmarks`` alone.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAYERS = ("mapping", "sim", "quality", "merge", "benchmarks")
ALLOWED = {
    "mapping": set(),
    "sim": {"mapping"},
    "quality": {"mapping"},
    "merge": {"mapping", "quality"},
    "benchmarks": {"mapping", "sim", "quality", "merge"},
}
THIRD_PARTY = {"torch": {"quality", "benchmarks"}, "rerun": {"benchmarks"}}


def imported_roots(path: Path) -> set[str]:
    """Top-level names of everything a module imports, wherever the import statement is."""
    roots: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                roots.add(node.args[0].value.split(".")[0])
    return roots


MODULES = [(layer, p) for layer in LAYERS for p in sorted((REPO / layer).rglob("*.py"))]


@pytest.mark.parametrize(("layer", "path"), MODULES, ids=[str(p.relative_to(REPO)) for _, p in MODULES])
def test_imports_point_down(layer, path):
    roots = imported_roots(path)
    upward = (roots & set(LAYERS)) - ALLOWED[layer] - {layer}
    assert not upward, f"{path.relative_to(REPO)} ({layer}) imports {sorted(upward)}, above or beside it"
    for lib, owners in THIRD_PARTY.items():
        assert lib not in roots or layer in owners, f"{path.relative_to(REPO)} imports {lib}"


#: Inside ``benchmarks``: which rooms each room may use (the CLI sits on top; ``seeds.py`` serves all).
ROOMS = {"bench": set(), "data": {"bench"}, "eval": {"bench", "data"}, "perf": {"bench", "data", "eval"}}
ROOMS["cli"] = set(ROOMS)


def imported_rooms(path: Path) -> set[str]:
    """The ``benchmarks`` subpackages a module imports (``benchmarks.X...`` -> ``X``)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return {n.split(".")[1] for n in names if n.startswith("benchmarks.") and n.count(".") >= 1} & set(ROOMS)


BENCH_MODULES = [p for layer, p in MODULES if layer == "benchmarks" and p.parent.name in ROOMS]


@pytest.mark.parametrize("path", BENCH_MODULES, ids=[str(p.relative_to(REPO)) for p in BENCH_MODULES])
def test_benchmark_rooms_import_one_way(path):
    room = path.parent.name
    beside = imported_rooms(path) - ROOMS[room] - {room}
    assert not beside, f"{path.relative_to(REPO)} ({room}/) imports {sorted(beside)}"


def test_rerun_only_in_the_recording_module():
    users = [p.relative_to(REPO) for _, p in MODULES if "rerun" in imported_roots(p)]
    assert all(p.name == "recording.py" for p in users), users


def test_the_checker_sees_function_level_imports(tmp_path):
    src = tmp_path / "m.py"
    src.write_text(
        "def f():\n    from merge import rules\n    import torch.nn\n    import benchmarks.cli.app\n"
    )
    assert imported_roots(src) == {"merge", "torch", "benchmarks"}
    assert imported_rooms(src) == {"cli"}
