"""The station's parts import each other without a cycle (subpackages and top-level modules of
``groundstation``), so each can be read, tested and replaced from below."""

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "groundstation"


def part_of(module: str) -> str:
    """``groundstation.plan.sqp`` → ``plan``; ``groundstation.pipeline`` → ``pipeline``."""
    bits = module.split(".")
    return bits[1] if len(bits) > 1 else bits[0]


def imports() -> dict[str, dict[str, str]]:
    """part → {part it imports: one file that does}, absolute imports of groundstation only."""
    found: dict[str, dict[str, str]] = defaultdict(dict)
    for path in ROOT.rglob("*.py"):
        module = ".".join(path.relative_to(ROOT.parent).with_suffix("").parts)
        source = part_of(module.removesuffix(".__init__"))
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            for name in names:
                if name.startswith("groundstation.") and part_of(name) != source:
                    found[source].setdefault(part_of(name), str(path.relative_to(ROOT.parent)))
    return found


def test_no_part_of_the_station_imports_one_that_imports_it_back():
    graph = imports()
    seen: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(part: str, path: list[str]) -> None:
        seen[part] = 1
        for nxt, where in graph.get(part, {}).items():
            if seen.get(nxt) == 1:
                cycle = [*path[path.index(nxt) :], nxt]
                raise AssertionError(f"import cycle {' → '.join(cycle)} (e.g. {where})")
            if nxt not in seen:
                visit(nxt, [*path, nxt])
        seen[part] = 2

    for part in sorted(graph):
        if part not in seen:
            visit(part, [part])


def test_control_knows_no_wire_format():
    """``groundstation/control`` imports nothing from ``drivers`` (bytes are bundling's)."""
    found = {}
    for path in (ROOT / "control").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            for name in names:
                if name == "drivers" or name.startswith("drivers."):
                    found.setdefault(name, str(path.relative_to(ROOT.parent)))
    assert not found, f"control imports drivers: {found}"
