"""The order stage: the sequence in which the planned areas are dug.

Areas are joined in the order of a small open travelling-salesman tour over their
entry/exit points (networkx's Christofides approximation on the symmetrised
exit→entry distances).
"""

from __future__ import annotations

import math

import networkx as nx


def order_areas(entries: list[tuple[float, float]], exits: list[tuple[float, float]]) -> list[int]:
    """Visiting order of areas: an open TSP path over exit→entry distances."""
    n = len(entries)
    if n <= 2:
        if n == 2:
            d01 = math.dist(exits[0], entries[1])
            d10 = math.dist(exits[1], entries[0])
            return [0, 1] if d01 <= d10 else [1, 0]
        return list(range(n))
    g = nx.Graph()
    for i in range(n):
        for j in range(i + 1, n):
            w = 0.5 * (math.dist(exits[i], entries[j]) + math.dist(exits[j], entries[i]))
            g.add_edge(i, j, weight=w)
    path = nx.approximation.traveling_salesman_problem(g, weight="weight", cycle=False)
    seen: list[int] = []
    for v in path:
        if v not in seen:
            seen.append(v)
    return seen


__all__ = ["order_areas"]
