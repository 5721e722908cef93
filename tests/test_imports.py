"""The package's layering: no module imports, even lazily inside a function, one that imports it back.

The graph is read from the source with ``ast`` (every ``import`` anywhere in a module counts,
function-level ones too, since a lazy import still ties the two modules together), so the test
needs no import side effects and names the modules of any cycle it finds.
"""

import ast
from pathlib import Path

import walkaid

PACKAGE_DIR = Path(walkaid.__file__).resolve().parent


def module_files(package_dir: Path = PACKAGE_DIR) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    files = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        files[".".join(parts)] = path
    return files


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the package's modules it imports (``from a import b`` counts a.b when b is a module)."""
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
            else:
                continue
            for target in targets:
                while target and target not in files:  # walkaid.x.Name -> walkaid.x
                    target = target.rpartition(".")[0]
                if target and target != name:
                    imported.add(target)
        graph[name] = imported
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [a, b, ..., a], or None (depth-first search)."""
    done: set[str] = set()
    for start in sorted(graph):
        path, on_path, stack = [], set(), [(start, iter(sorted(graph[start])))]
        if start in done:
            continue
        path.append(start)
        on_path.add(start)
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                path.pop()
                on_path.discard(node)
                done.add(node)
            elif child in on_path:
                return path[path.index(child):] + [child]
            elif child not in done:
                stack.append((child, iter(sorted(graph[child]))))
                path.append(child)
                on_path.add(child)
    return None


def test_the_cycle_finder_finds_a_cycle_and_reads_relative_imports(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "sub" / "a.py").write_text("from . import b\n")
    (package / "sub" / "b.py").write_text("def later():\n    from pkg.sub.c import thing\n")
    (package / "sub" / "c.py").write_text("from ..sub.a import x\n")
    graph = import_graph(module_files(package))
    assert graph["pkg.sub.a"] == {"pkg.sub", "pkg.sub.b"} and graph["pkg.sub.c"] == {"pkg.sub.a"}
    assert find_cycle(graph) == ["pkg.sub.a", "pkg.sub.b", "pkg.sub.c", "pkg.sub.a"]
    (package / "sub" / "c.py").write_text("x = 1\n")
    assert find_cycle(import_graph(module_files(package))) is None


def test_walkaid_has_no_import_cycle():
    graph = import_graph(module_files())
    assert "walkaid.runtime.loop" in graph and "walkaid.runtime.audio" in graph["walkaid.runtime.loop"]  # it read the package
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_live_aid_imports_no_offline_area():
    """``walkaid/runtime`` is what runs on the wearer's laptop: no replay, bench, training, export or evaluation."""
    offline = ("walkaid.replay", "walkaid.bench", "walkaid.train", "walkaid.export", "walkaid.evaluate")
    graph = import_graph(module_files())
    reach = {name: sorted(t for t in imported if t.startswith(offline))
             for name, imported in graph.items() if name.startswith("walkaid.runtime")}
    assert {name: targets for name, targets in reach.items() if targets} == {}
