"""How every bench gives its results: spreads, the aligned table, plain JSON."""

import statistics

import numpy as np


def spread(values: list[float]) -> dict[str, float]:
    """min / median / max of ``values``."""
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def format_table(results: dict, indent: str = "") -> str:
    """Aligned ``name  value`` lines; a spread as its values joined by "/" with their names
    (min/median/max, or min/median/p95/max); a table of spreads indented under its name."""
    lines = []
    for name, value in results.items():
        if isinstance(value, dict) and any(isinstance(v, dict) for v in value.values()):
            lines.append(f"{indent}{name}")
            lines.append(format_table(value, indent + "  "))
            continue
        if isinstance(value, dict):
            numbers = all(isinstance(v, (int, float)) for v in value.values())
            if numbers and value:
                value = " / ".join(f"{v:.4g}" for v in value.values()) + (f"  ({'/'.join(value)})")
        elif isinstance(value, float):
            value = f"{value:.4g}"
        elif isinstance(value, list) and all(isinstance(v, float) for v in value):
            value = " ".join(f"{v:.3g}" for v in value)
        lines.append(f"{indent}{name:{28 - len(indent)}s} {value}")
    return "\n".join(lines)


def jsonable(results: dict) -> dict:
    """``results`` with numpy scalars turned into plain numbers for ``json.dumps``."""

    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, np.generic):
            return value.item()
        return value

    return plain(results)
