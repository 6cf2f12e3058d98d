"""The package's floors: every module imports only from its own subpackage or a lower floor.

Read from the source (ast), lazy imports inside functions included, so an arrow that runs back
up fails here even when no test happens to execute it. `python tests/test_import_graph.py`
prints the graph, floor by floor.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "pirlnav"

FLOORS = (
    ("atomic", "config", "devices"),
    ("layout",),
    ("sim",),
    ("task",),
    ("experts", "policy"),
    ("learn", "teleop"),
    ("evaluate",),
    ("api",),
    ("experiments",),
    ("cli_flags",),
    ("cli",),
)
"""Bottom to top (README, Layout). A module of a floor imports from its own subpackage (or
top-level module) and from lower floors only."""
FLOOR = {name: k for k, names in enumerate(FLOORS) for name in names}


def part_of(path: Path) -> str:
    """The subpackage (or top-level module) a source file belongs to."""
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def imported_parts(tree: ast.AST) -> set[str]:
    """The pirlnav subpackages and top-level modules a module's code imports."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods = (
                [f"pirlnav.{a.name}" for a in node.names]
                if node.module == "pirlnav"
                else [node.module]
            )
        elif isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        else:
            continue
        out |= {m.split(".")[1] for m in mods if m.startswith("pirlnav.")}
    return out


def import_graph() -> dict[str, set[str]]:
    """{part: parts it imports} over every source file (`__init__` and `__main__` included)."""
    graph = defaultdict(set)
    for path in sorted(SRC.rglob("*.py")):
        part = part_of(path)
        graph[part] |= imported_parts(ast.parse(path.read_text(), str(path))) - {part}
    return dict(graph)


def test_every_part_is_on_a_floor():
    parts = {part_of(p) for p in SRC.rglob("*.py")} - {"__init__", "__main__"}
    assert parts <= set(FLOOR), f"give these a floor in FLOORS: {sorted(parts - set(FLOOR))}"


def test_no_import_runs_back_up():
    upward = [
        (part, other)
        for part, others in import_graph().items()
        if part in FLOOR
        for other in others
        if FLOOR.get(other, -1) >= FLOOR[part]
    ]
    assert upward == [], "imports that do not go down a floor: " + ", ".join(
        f"{a} -> {b}" for a, b in upward
    )


def test_the_check_sees_lazy_imports():
    tree = ast.parse("def f():\n    from pirlnav.learn.runs import RunDir\n")
    assert imported_parts(tree) == {"learn"}
    assert imported_parts(ast.parse("from pirlnav import api\nimport pirlnav.sim.agent")) == {
        "api",
        "sim",
    }


if __name__ == "__main__":
    graph = import_graph()
    for k, names in enumerate(FLOORS):
        for name in names:
            print(f"{k} {name:12s} -> {', '.join(sorted(graph.get(name, ()))) or '-'}")


CLI_MAY_IMPORT = {
    "pirlnav.api": "the work of every command",
    "pirlnav.experiments.quickstart": "the floor above the API: pipelines of API calls",
    "pirlnav.experiments.reproduce": "the same",
    "pirlnav.cli_flags": "flags made from the configs",
    "pirlnav.learn.configs": "the configs a command's flags set",
    "pirlnav.policy.config": "parsing --policy-set's text into config fields",
    "pirlnav.task.benchmark": "--benchmark's choices",
    "pirlnav.devices": "--device's choices",
    "pirlnav.layout": "where things are",
    "pirlnav.atomic": "writing --json files",
}
"""What cli.py may import, and why: every command goes through `pirlnav.api` (or an
experiment built on it); the rest only makes and checks the flags."""


def test_every_command_does_its_work_through_the_api():
    tree = ast.parse((SRC / "cli.py").read_text())
    imported = {
        node.module
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pirlnav")
    }
    assert "pirlnav.api" in imported
    assert imported <= CLI_MAY_IMPORT.keys(), sorted(imported - CLI_MAY_IMPORT.keys())
