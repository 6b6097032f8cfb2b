"""The package's layout rules: no import cycle between hdrnet's modules, no source file over
500 lines, and the exposure cycle's rules in one module."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hdrnet"
MAX_LINES = 500


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """hdrnet modules a file imports at module level (imports inside functions are deferred on
    purpose and cannot form a cycle at import time; TYPE_CHECKING blocks never run)."""
    tree = ast.parse(path.read_text())
    own = _module_name(path)
    found: set[str] = set()

    def visit(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            if isinstance(node, (ast.If, ast.Try)):
                visit(node.body + node.orelse + getattr(node, "finalbody", [])
                      + [s for h in getattr(node, "handlers", []) for s in h.body])
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                # the deepest hdrnet module the name lies in
                while name and name not in modules:
                    name = name.rpartition(".")[0]
                if name and name != own:
                    found.add(name)

    visit(tree.body)
    return found


def test_no_import_cycle():
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {m: _imports(p, set(files)) for m, p in files.items()}
    # a package's __init__ re-exporting its children is not a cycle with them
    for m in graph:
        graph[m] = {d for d in graph[m] if not (d.startswith(m + ".") and files[m].name
                                                == "__init__.py")}
    state: dict[str, int] = {}
    path: list[str] = []

    def walk(m: str) -> None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                pytest.fail("import cycle: " + " -> ".join(path[path.index(d):] + [d]))
            if d not in state:
                walk(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            walk(m)


def test_the_cycle_finder_finds_a_cycle(tmp_path, monkeypatch):
    """The check above can fail: two modules importing each other are reported."""
    pkg = tmp_path / "hdrnet"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from hdrnet.b import x\n")
    (pkg / "b.py").write_text("import hdrnet.a\nx = 1\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", pkg)
    with pytest.raises(pytest.fail.Exception, match="import cycle: hdrnet.a -> hdrnet.b -> hdrnet.a"):
        test_no_import_cycle()


def test_no_source_file_over_500_lines():
    long = {str(p.relative_to(PACKAGE.parent)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_window_rule_has_one_home():
    """N = 2K - 1 and the windows come from hdrnet.cycle wherever they are used."""
    from hdrnet import cycle, inference, predict
    from hdrnet.data.real import clips
    from hdrnet.models import network

    assert inference.window_indices is cycle.window_indices
    assert predict.window_indices is cycle.window_indices
    assert clips.window_indices is cycle.window_indices
    assert network.group_offsets is cycle.group_offsets
    assert cycle.window_indices(0, 7, 3) == [1, 2, 0, 1, 2]
    assert cycle.window_indices(6, 7, 2) == [5, 6, 5]
