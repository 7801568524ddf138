"""The import graph stays one way (README, Architecture): read from the source with
``ast``, every import counted, also those inside functions."""

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "quadpilot"


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module a file imports (absolute names), at any depth of the file."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    return {name: {m for m in _imports(path) if m.startswith("quadpilot")} | (
        {m for m in _imports(path) if m.split(".")[0] in ("pymavlink", "sitl")})
        for name, path in modules.items()}  # fmt: skip


def _reaches(graph, start: str, prefixes: tuple[str, ...]) -> list[str]:
    return sorted(m for m in graph[start] if m.startswith(prefixes))


def test_the_autopilot_step_does_no_io(graph):
    for name in graph:
        if name.startswith("quadpilot.autopilot"):
            bad = _reaches(graph, name, ("quadpilot.link", "quadpilot.loop", "quadpilot.commands",
                                         "quadpilot.flight", "pymavlink"))  # fmt: skip
            assert not bad, f"{name} imports {bad}"


def test_link_and_startup_import_nothing_from_the_commands_or_the_loop(graph):
    for name in graph:
        if name.startswith("quadpilot.link"):
            bad = _reaches(
                graph, name, ("quadpilot.commands", "quadpilot.loop", "quadpilot.flight")
            )
            assert not bad, f"{name} imports {bad}"


def test_only_link_imports_pymavlink_and_only_the_sitl_command_imports_sitl(graph):
    for name in graph:
        if any(m.startswith("pymavlink") for m in graph[name]):
            assert name.startswith("quadpilot.link"), name
        if any(m.split(".")[0] == "sitl" for m in graph[name]):
            assert name == "quadpilot.commands.sitl", name


def test_no_import_cycle(graph):
    """Tarjan's strongly connected components over quadpilot's modules: none has two."""
    nodes = {n: {m for m in deps if m in graph} for n, deps in graph.items()}
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in nodes[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in nodes:
        if v not in index:
            visit(v)
    assert cycles == []
