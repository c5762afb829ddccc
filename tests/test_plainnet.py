"""Our own plain-XML street grids: arterials, dropped streets and one-ways stay drivable."""

from __future__ import annotations

import dataclasses

from simdata.town.plainnet import _strongly_connected, plan_streets
from simdata.town.recipe import get_style


def test_boulevard_arterials_have_more_lanes_and_speed():
    net = get_style("boulevard").network
    _, streets = plan_streets(net, seed=0)
    arterials = [s for s in streets if s.priority > 1]
    side = [s for s in streets if s.priority == 1]
    assert arterials and side
    assert {s.lanes for s in arterials} == {net.layout.arterial_lanes}
    assert {s.lanes for s in side} == {net.lanes}
    assert min(s.speed_mps for s in arterials) > max(s.speed_mps for s in side)


def test_old_town_drops_streets_and_adds_one_ways_but_stays_connected():
    net = get_style("oldtown").network
    layout = net.layout
    nodes, streets = plan_streets(net, seed=4)
    full = (layout.x_number - 1) * layout.y_number + layout.x_number * (layout.y_number - 1)
    assert len(streets) == round(full * (1 - layout.drop_fraction))
    assert sum(s.oneway is not None for s in streets) > 0.2 * len(streets)
    assert _strongly_connected(streets)
    # jitter moves junctions off the regular grid, by at most jitter_m
    offsets = [abs(x - i * layout.x_length_m) for (i, _), (x, _) in nodes.items()]
    assert 0 < max(offsets) <= layout.jitter_m


def test_same_seed_same_plan_and_other_seed_other_plan():
    net = get_style("oldtown").network
    assert plan_streets(net, 1) == plan_streets(net, 1)
    assert plan_streets(net, 1) != plan_streets(net, 2)


def test_no_jitter_gives_a_regular_grid():
    net = get_style("oldtown").network
    net = dataclasses.replace(net, layout=dataclasses.replace(net.layout, jitter_m=0.0))
    nodes, _ = plan_streets(net, seed=0)
    assert all(x == i * net.layout.x_length_m for (i, _), (x, _) in nodes.items())
