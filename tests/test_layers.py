"""The import layers (issue 22): skelpipe's data layer at the bottom, skelwam_model above it, the
stages, benchmark and CLI on top; no import cycle between modules.

Every import counts, module-level or inside a function (only ``if TYPE_CHECKING:`` blocks, which
never run, are left out), so a cycle cannot hide behind a function-local import.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("skelpipe", "skelwam_model")
#: skelpipe's data layer: the dataset format and the array conventions it is written in
DATA_LAYER = ("skelpipe.dataset", "skelpipe.keypoints", "skelpipe.skeleton", "skelpipe.camera", "skelpipe.errors",
              "skelpipe.hashing", "skelpipe.progress", "skelpipe.threads", "skelpipe.video", "skelpipe.video_settings",
              "skelpipe.rotation6d",
              "skelpipe.config")
#: the only modules that call the model package
MODEL_CALLERS = ("skelpipe.stages", "skelpipe.bench", "skelpipe.cli")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def in_group(name: str, group: tuple[str, ...]) -> bool:
    return any(name == g or name.startswith(g + ".") for g in group)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """The project modules ``path`` imports (``from pkg import mod`` counts as ``pkg.mod``)."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for n in child.orelse:
                    visit(n)
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                found.add(base)
                found.update(f"{base}.{a.name}" for a in child.names if f"{base}.{a.name}" in modules)
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in found if m in modules and m != me}


def graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    modules = {module_name(p) for p in files}
    return {module_name(p): imports_of(p, modules) for p in files}


def test_the_model_package_imports_only_the_data_layer():
    bad = sorted(f"{m} -> {t}" for m, ts in graph().items() if m.startswith("skelwam_model")
                 for t in ts if t.startswith("skelpipe") and t != "skelpipe" and not in_group(t, DATA_LAYER))
    assert not bad, "skelwam_model reaches above skelpipe's data layer:\n" + "\n".join(bad)


def test_only_stages_benchmark_and_cli_call_the_model_package():
    bad = sorted(f"{m} -> {t}" for m, ts in graph().items() if m.startswith("skelpipe") and not in_group(m, MODEL_CALLERS)
                 for t in ts if t.startswith("skelwam_model"))
    assert not bad, "\n".join(bad)


def test_the_data_layer_imports_nothing_above_it():
    bad = sorted(f"{m} -> {t}" for m, ts in graph().items() if in_group(m, DATA_LAYER)
                 for t in ts if t != "skelpipe" and not in_group(t, DATA_LAYER))
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    g = graph()
    cycles, state = [], {}

    def walk(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(g[node]):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                walk(nxt, stack + [nxt])
        state[node] = "done"

    for start in sorted(g):
        if start not in state:
            walk(start, [start])
    assert not cycles, f"{len(cycles)} import cycles, e.g.\n" + "\n".join(" -> ".join(c) for c in cycles[:10])


def test_the_cli_is_wiring_only():
    """cli.py declares the app and its command table; no command logic (functions, classes) lives there."""
    tree = ast.parse((ROOT / "skelpipe" / "cli.py").read_text())
    defined = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    assert defined == ["main"]
