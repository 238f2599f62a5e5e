"""The library's imports flow one way: no module of ``src/maskgd`` imports, however indirectly, one
that imports it, and none hides such a circle under ``TYPE_CHECKING`` or inside a function (every
import counts, wherever it sits). And every DVC stage depends on the library code it runs, so that a
change to it runs the stage again."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGE = "maskgd"


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(
    tree: ast.Module, name: str, is_package: bool, modules: set[str], anywhere: bool = True
) -> set[str]:
    """The project's modules that ``tree`` (the module ``name``) imports, anywhere in it or, with
    ``anywhere=False``, at its top level (what importing it runs): ``from A import B`` names the module
    ``A.B`` where there is one, else ``A``."""
    found = set()
    for node in ast.walk(tree) if anywhere else tree.body:
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                found.add(f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else source)
    return {module for module in found if module in modules and module != name}


def library_paths() -> dict[str, Path]:
    """Each module of the package -> its file."""
    return {module_name(path): path for path in sorted((SRC / PACKAGE).rglob("*.py"))}


def import_graph(anywhere: bool = True) -> tuple[dict[str, set[str]], dict[str, ast.Module]]:
    """Each module of the package -> the project's modules it imports (``anywhere``, or at its top
    level), and each module's syntax tree."""
    paths = library_paths()
    trees = {name: ast.parse(path.read_text(), str(path)) for name, path in paths.items()}
    modules = set(paths)
    graph = {
        name: imported_modules(tree, name, paths[name].name == "__init__.py", modules, anywhere)
        for name, tree in trees.items()
    }
    return graph, trees


def files_a_script_runs(script: Path, graph: dict[str, set[str]], paths: dict[str, Path]) -> set[str]:
    """The project's files, relative to the repository, that running ``script`` (a stage's) imports: its
    top-level imports and theirs in ``graph`` (:func:`import_graph` at the top level), the packages they
    sit in, and ``pipelines/common.py`` where it is imported. Imports inside a function run only where it
    is called (``pipelines/common.py``'s of a training's parent, in the training stages alone), so they
    are not followed."""
    sources = {script: ast.parse(script.read_text(), str(script))}
    if any(isinstance(node, ast.ImportFrom) and node.module == "common" for node in sources[script].body):
        common = ROOT / "pipelines" / "common.py"
        sources[common] = ast.parse(common.read_text(), str(common))
    todo = [m for tree in sources.values() for m in imported_modules(tree, "__main__", False, set(graph), False)]
    seen: set[str] = set()
    while todo:
        module = todo.pop()
        if module not in seen:
            seen.add(module)
            parts = module.split(".")
            todo += [*graph[module], *(".".join(parts[:i]) for i in range(1, len(parts)))]
    return {str(path.relative_to(ROOT)) for path in sources} | {str(paths[m].relative_to(ROOT)) for m in seen}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One import circle through each strongly connected group of modules (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for imported in sorted(graph[module]):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            group = []
            while True:
                member = stack.pop()
                group.append(member)
                if member == module:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return groups


def type_checking_imports(tree: ast.Module) -> list[int]:
    """The lines of the imports under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``)."""
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.If):
            continue
        test = node.test
        if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
            isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
        ):
            lines += [n.lineno for n in ast.walk(node) if isinstance(n, ast.Import | ast.ImportFrom)]
    return lines


def test_the_graph_sees_the_modules_and_their_imports():
    graph, _ = import_graph()
    assert {"maskgd.pipeline", "maskgd.overlays", "maskgd.data.cornell", "maskgd.grasp"} <= set(graph)
    assert "maskgd.grasp" in graph["maskgd.overlays"] and "maskgd.training.grasping" in graph["maskgd.pipeline"]


def test_cycles_finds_a_circle_however_long():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_the_library():
    graph, _ = import_graph()
    assert cycles(graph) == []


def test_no_import_under_type_checking():
    _, trees = import_graph()
    hidden = {name: lines for name, tree in trees.items() if (lines := type_checking_imports(tree))}
    assert hidden == {}


def test_the_readers_and_the_labeller_import_no_torch():
    # Reading Cornell or Jacquard files and labelling masks needs numpy and OpenCV only; torch, a second
    # to import, comes with the models (maskgd.models.to_tensor is where an image becomes a tensor).
    code = "import sys, maskgd.data, maskgd.labeller; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


# Files a stage imports that cannot change what it writes: the package's version and lazy attribute.
NOT_A_STAGE_DEPENDENCY = {"src/maskgd/__init__.py"}


def test_every_stage_depends_on_the_code_it_runs():
    # A stage that imports a module its deps do not name is not run again when that module changes,
    # and DVC keeps its stale outputs: the to_tensor move (6febdf7) would have left the segment stage's.
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    graph, _ = import_graph(anywhere=False)
    paths = library_paths()
    missing = {}
    for name, stage in stages.items():
        deps = [str(dep).rstrip("/") for dep in stage["deps"]]
        runs = files_a_script_runs(ROOT / stage["cmd"].split()[1], graph, paths) - NOT_A_STAGE_DEPENDENCY
        uncovered = sorted(f for f in runs if not any(f == dep or f.startswith(dep + "/") for dep in deps))
        if uncovered:
            missing[name] = uncovered
    assert missing == {}
