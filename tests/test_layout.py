"""The layout shows the data flow: no import cycle between modules, no package import hidden in a
function, and the simulator and the OCP core stand apart from what sits above them."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"biorob_ocp": "biorob_ocp", "sim": "biorob_ocp.sim", "problems": "biorob_ocp.problems"}
LAZY_ALLOWED = {"biorob_ocp.cli"}  # the CLI imports a command's modules when it runs (start-up time, Ctrl-C)


def _modules() -> dict[str, Path]:
    out = {}
    for folder, package in FOLDERS.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            out[".".join((package, *parts))] = path
    return out


MODULES = _modules()


def _target(module: str, path: Path, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The package modules an import statement loads (a ``from X import name`` of a submodule counts)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.startswith("biorob_ocp")]
    if node.level:
        base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        base = base[: len(base) - node.level + 1]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    if not source.startswith("biorob_ocp"):
        return []
    return [f"{source}.{a.name}" if f"{source}.{a.name}" in MODULES else source for a in node.names]


def _imports(lazy: bool) -> dict[str, set[str]]:
    """Per module, what it imports at module level (``lazy``: inside functions)."""
    graph = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and (node.col_offset > 0) == lazy:
                found.update(t for t in _target(module, path, node) if t in MODULES and t != module)
        graph[module] = found
    return graph


def test_no_module_imports_another_that_imports_it_back():
    graph = _imports(lazy=False)
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not cycles, f"import cycles: {cycles}"


def test_no_package_import_is_hidden_in_a_function():
    hidden = {m: sorted(t) for m, t in _imports(lazy=True).items() if t and m not in LAZY_ALLOWED}
    assert not hidden, f"imports inside functions: {hidden}"


@pytest.mark.parametrize(
    "stage, forbidden",
    [
        # the simulator shares the robot model, never the planner's or the OCP core's code
        (
            "biorob_ocp.sim",
            (
                "biorob_ocp.ocp",
                "biorob_ocp.problems",
                "biorob_ocp.planning",
                "biorob_ocp.timing",
                "biorob_ocp.verification",
                "biorob_ocp.pipeline",
                "biorob_ocp.task",
            ),
        ),
        # the OCP core knows no controller and no problem
        (
            "biorob_ocp.ocp",
            (
                "biorob_ocp.sim",
                "biorob_ocp.problems",
                "biorob_ocp.planning",
                "biorob_ocp.verification",
                "biorob_ocp.pipeline",
            ),
        ),
        # the planner does not import the verifier: handing a checked plan over is a step above both
        ("biorob_ocp.planning", ("biorob_ocp.verification", "biorob_ocp.pipeline")),
        ("biorob_ocp.verification", ("biorob_ocp.pipeline", "biorob_ocp.viewing")),
        (
            "biorob_ocp.robot",
            ("biorob_ocp.task", "biorob_ocp.timing", "biorob_ocp.ocp", "biorob_ocp.sim", "biorob_ocp.world"),
        ),
        # the cell stands on the robot: the task, the OCP and the checks use it
        (
            "biorob_ocp.world",
            (
                "biorob_ocp.task",
                "biorob_ocp.timing",
                "biorob_ocp.ocp",
                "biorob_ocp.sim",
                "biorob_ocp.planning",
                "biorob_ocp.verification",
                "biorob_ocp.pipeline",
                "biorob_ocp.problems",
            ),
        ),
        ("biorob_ocp.common", ("biorob_ocp.robot", "biorob_ocp.task", "biorob_ocp.ocp", "biorob_ocp.sim")),
    ],
)
def test_a_stage_does_not_reach_up(stage, forbidden):
    graph = _imports(lazy=False)
    reached = {
        m: sorted(t for t in targets if t.startswith(forbidden))
        for m, targets in graph.items()
        if m == stage or m.startswith(stage + ".")
    }
    assert not any(reached.values()), {m: t for m, t in reached.items() if t}


def test_the_import_graph_is_read():
    """The checks above see the real graph: the pipeline reaches the planner and the verifier."""
    graph = _imports(lazy=False)
    assert "biorob_ocp.planning.planner" in graph["biorob_ocp.pipeline.handover"]
    assert "biorob_ocp.verification.checks" in graph["biorob_ocp.pipeline.handover"]
    assert "biorob_ocp.sim.closed_loop" in graph["biorob_ocp.problems.model_plants"]
