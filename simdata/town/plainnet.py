"""Street grids generated as SUMO plain XML (nodes and edges) for netconvert.

This covers the layouts netgenerate cannot make: arterial boulevards with more lanes than
their side streets, and old-town blocks with crooked, missing and one-way streets. Pure
functions over numpy; the output is deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from simdata import seeds
from simdata.town.network import PARKING_CLASS
from simdata.town.recipe import NetworkRecipe, PlainLayout


@dataclass(frozen=True)
class Street:
    """An undirected street between two grid nodes."""

    a: tuple[int, int]
    b: tuple[int, int]
    lanes: int
    speed_mps: float
    priority: int
    # None: two-way; True: only a -> b; False: only b -> a
    oneway: bool | None = None


def _node_id(node: tuple[int, int]) -> str:
    return f"n{node[0]}_{node[1]}"


def _is_arterial(index: int, every: int) -> bool:
    # every k-th row/column starting with the second, so arterials are not on the fringe
    return every > 0 and index % every == 1 % every


def _reachable(start: tuple[int, int], adjacency: dict) -> set:
    seen, todo = {start}, [start]
    while todo:
        node = todo.pop()
        for nxt in adjacency.get(node, ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def _adjacency(streets: list[Street], directed: bool) -> dict:
    adj: dict = {}
    for s in streets:
        if not directed or s.oneway in (None, True):
            adj.setdefault(s.a, set()).add(s.b)
        if not directed or s.oneway in (None, False):
            adj.setdefault(s.b, set()).add(s.a)
    return adj


def _strongly_connected(streets: list[Street]) -> bool:
    """Every node reaches every other by driving the allowed directions."""
    forward = _adjacency(streets, directed=True)
    nodes = {s.a for s in streets} | {s.b for s in streets}
    start = next(iter(sorted(nodes)))
    if _reachable(start, forward) != nodes:
        return False
    backward: dict = {}
    for a, outs in forward.items():
        for b in outs:
            backward.setdefault(b, set()).add(a)
    return _reachable(start, backward) == nodes


def plan_streets(network: NetworkRecipe, seed: int) -> tuple[dict, list[Street]]:
    """Node positions {(i, j): (x, y)} and the street list for a plain-grid recipe."""
    layout = network.layout
    if not isinstance(layout, PlainLayout):
        raise ValueError(f"plan_streets needs a plain layout, got {type(layout).__name__}")
    rng = np.random.default_rng(seed)
    nodes = {}
    for i in range(layout.x_number):
        for j in range(layout.y_number):
            jitter = (
                rng.uniform(-layout.jitter_m, layout.jitter_m, size=2) if layout.jitter_m else np.zeros(2)
            )
            nodes[(i, j)] = (
                round(i * layout.x_length_m + float(jitter[0]), 2),
                round(j * layout.y_length_m + float(jitter[1]), 2),
            )

    side_speed = network.speed_kmh / 3.6
    arterial_speed = layout.arterial_speed_kmh / 3.6
    streets = []
    for i, j in sorted(nodes):
        for di, dj in ((1, 0), (0, 1)):
            other = (i + di, j + dj)
            if other not in nodes:
                continue
            # a horizontal street lies on row j, a vertical one on column i
            arterial = _is_arterial(j if di else i, layout.arterial_every)
            streets.append(
                Street(
                    a=(i, j),
                    b=other,
                    lanes=layout.arterial_lanes if arterial else network.lanes,
                    speed_mps=arterial_speed if arterial else side_speed,
                    priority=3 if arterial else 1,
                )
            )

    # Remove side streets while the town stays connected.
    n_drop = int(round(layout.drop_fraction * len(streets)))
    order = rng.permutation(len(streets))
    dropped: set[int] = set()
    all_nodes = set(nodes)
    for index in order:
        if len(dropped) >= n_drop:
            break
        if streets[index].priority > 1:
            continue
        kept = [s for k, s in enumerate(streets) if k not in dropped and k != index]
        if _reachable(next(iter(sorted(all_nodes))), _adjacency(kept, directed=False)) == all_nodes:
            dropped.add(index)
    streets = [s for k, s in enumerate(streets) if k not in dropped]

    # Make some side streets one-way, keeping every node reachable from every other.
    n_oneway = int(round(layout.oneway_fraction * sum(s.priority == 1 for s in streets)))
    made = 0
    for index in rng.permutation(len(streets)):
        if made >= n_oneway:
            break
        street = streets[index]
        if street.priority > 1:
            continue
        trial = list(streets)
        trial[index] = Street(
            street.a, street.b, street.lanes, street.speed_mps, street.priority, oneway=bool(rng.integers(2))
        )
        if _strongly_connected(trial):
            streets = trial
            made += 1
    return nodes, streets


def signalised(streets: list[Street], threshold_kmh: float) -> set[tuple[int, int]]:
    """The junctions that get traffic lights: 3+ streets meet, and the speed limits of the
    driving lanes entering add up to at least `threshold_kmh`. This is the rule of SUMO's
    tls.guess, applied here so that parking lanes (which netconvert would count) do not."""
    incoming: dict[tuple[int, int], float] = {}
    streets_at: dict[tuple[int, int], int] = {}
    for s in streets:
        kmh = s.lanes * s.speed_mps * 3.6
        for node, enters in ((s.b, s.oneway in (None, True)), (s.a, s.oneway in (None, False))):
            streets_at[node] = streets_at.get(node, 0) + 1
            if enters:
                incoming[node] = incoming.get(node, 0.0) + kmh
    return {n for n, count in streets_at.items() if count >= 3 and incoming.get(n, 0.0) >= threshold_kmh}


def write_plain(network: NetworkRecipe, seed: int, nodes_file: Path, edges_file: Path) -> None:
    """Write the plain-XML node and edge files that netconvert turns into a network."""
    nodes, streets = plan_streets(network, seed)
    used = {s.a for s in streets} | {s.b for s in streets}
    lights = signalised(streets, network.tls_threshold_kmh)
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", "<nodes>"]
    for key in sorted(used):
        x, y = nodes[key]
        kind = ' type="traffic_light"' if key in lights else ""
        lines.append(f'    <node id={quoteattr(_node_id(key))} x="{x:.2f}" y="{y:.2f}"{kind}/>')
    lines.append("</nodes>")
    nodes_file.write_text("\n".join(lines) + "\n", encoding="utf-8")

    # parking lanes drawn apart from the streets, so a recipe's parking leaves its streets as they were
    parking = seeds.stream(seed, seeds.PARKING_SIDES)
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", "<edges>"]
    for s in streets:
        ends = []
        if s.oneway in (None, True):
            ends.append((s.a, s.b))
        if s.oneway in (None, False):
            ends.append((s.b, s.a))
        for a, b in ends:
            head = (
                f'    <edge id="{_node_id(a)}_{_node_id(b)}" from="{_node_id(a)}" '
                f'to="{_node_id(b)}" numLanes="{{lanes}}" speed="{s.speed_mps:.2f}" '
                f'priority="{s.priority}"'
            )
            if parking.random() < network.parking_fraction:
                # lane 0 at the kerb, for parked cars only (SUMO's custom1 class, which no
                # vehicle type has); netconvert's guessed sidewalk goes outside it
                lines.append(
                    head.format(lanes=s.lanes + 1) + f'>\n        <lane index="0" allow="{PARKING_CLASS}" '
                    f'width="{network.parking_width_m:.2f}"/>\n    </edge>'
                )
            else:
                lines.append(head.format(lanes=s.lanes) + "/>")
    lines.append("</edges>")
    edges_file.write_text("\n".join(lines) + "\n", encoding="utf-8")
