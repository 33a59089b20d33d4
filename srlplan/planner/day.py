"""Day plans: the sequence of configurations that minimises reconfiguration.

A layered graph: one layer per task holding its feasible candidates. Edge cost
between consecutive tasks' candidates (paper, "Reconfiguration Strategy":
placement p and module count n change):

    placement_change * [p != p']  +  module_change * (removed + added)

where a stack is changed from the tip: with l the length of the common prefix
of the two stacks (base first), removed = n - l, added = n' - l. The order is
lexicographic, (reconfiguration cost, sum of the chosen candidates' ranks):
among equally cheap sequences the better-ranked configurations win, and no
rank difference ever outweighs a real reconfiguration cost. networkx finds it
in two passes over the layered DiGraph: Dijkstra from the start and from the
end keeps the edges that lie on some cheapest path, then a shortest path by
rank over that sub-graph breaks the ties (a 1e-3-per-rank bonus folded into
one edge weight outweighed real costs below 1e-3 x the ranks).
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx

from srlplan.planner.schema import DaySpec
from srlplan.planner.evaluate import Candidate
from srlplan.planner.solver import Solution


def module_changes(a: tuple[str, ...], b: tuple[str, ...]) -> tuple[int, int]:
    """(removed, added) to turn stack ``a`` into ``b`` by working from the tip."""
    lcp = 0
    for x, y in zip(a, b):
        if x != y:
            break
        lcp += 1
    return len(a) - lcp, len(b) - lcp


@dataclass
class DayStep:
    task: str
    candidate: Candidate
    placement_changed: bool
    removed: int
    added: int


@dataclass
class DayPlan:
    name: str
    steps: list[DayStep]
    cost: float          # reconfiguration cost after the first task's set-up
    infeasible: list[str]

    def to_json(self) -> dict:
        cost = None if self.infeasible else round(self.cost, 6)   # JSON has no Infinity
        return {"day": self.name, "cost": cost,
                "infeasible_tasks": list(self.infeasible),
                "steps": [{"task": s.task, "placement": s.candidate.placement,
                           "n": s.candidate.n, "modules": list(s.candidate.modules),
                           "autonomy": s.candidate.choice.autonomy,
                           "rule": s.candidate.choice.rule,
                           "placement_changed": s.placement_changed,
                           "modules_removed": s.removed, "modules_added": s.added}
                          for s in self.steps]}


def plan_day(day: DaySpec, solutions: list[Solution]) -> DayPlan:
    """Shortest path over the layered graph of the tasks' feasible candidates."""
    infeasible = [s.task.spec.name for s in solutions if s.chosen is None]
    if infeasible:
        return DayPlan(name=day.name, steps=[], cost=float("inf"), infeasible=infeasible)
    layers = [[c for c in s.candidates if c.feasible] for s in solutions]   # in rank order
    costs = day.costs

    def change(a: Candidate, b: Candidate) -> float:
        removed, added = module_changes(a.modules, b.modules)
        return costs.placement_change * (a.placement != b.placement) \
            + costs.module_change * (removed + added)

    start, end = "start", "end"
    G = nx.DiGraph()
    G.add_edges_from((start, (0, j), {"cost": 0.0, "rank": j}) for j in range(len(layers[0])))
    for i in range(1, len(layers)):
        G.add_edges_from(((i - 1, a), (i, b), {"cost": change(ca, cb), "rank": b})
                         for a, ca in enumerate(layers[i - 1]) for b, cb in enumerate(layers[i]))
    G.add_edges_from(((len(layers) - 1, j), end, {"cost": 0.0, "rank": 0})
                     for j in range(len(layers[-1])))
    from_start = nx.single_source_dijkstra_path_length(G, start, weight="cost")
    to_end = nx.single_source_dijkstra_path_length(G.reverse(copy=False), end, weight="cost")
    total = from_start[end]
    tol = 1e-9 * max(1.0, total)
    cheapest = [(u, v) for u, v, w in G.edges(data="cost")
                if abs(from_start[u] + w + to_end[v] - total) <= tol]
    nodes = nx.shortest_path(G.edge_subgraph(cheapest), start, end, weight="rank")[1:-1]
    path = [j for _, j in nodes]
    cost = 0.0
    steps = []
    prev: Candidate | None = None
    for i, j in enumerate(path):
        c = layers[i][j]
        if prev is None:
            removed, added, moved = 0, c.n, False
        else:
            removed, added = module_changes(prev.modules, c.modules)
            moved = prev.placement != c.placement
            cost += change(prev, c)
        steps.append(DayStep(task=solutions[i].task.spec.name, candidate=c,
                             placement_changed=moved, removed=removed, added=added))
        prev = c
    return DayPlan(name=day.name, steps=steps, cost=float(cost), infeasible=[])
