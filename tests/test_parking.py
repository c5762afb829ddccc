"""Kerbside parking: parking lanes in the plain towns, parked cars on them, nothing else there."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import Point
from shapely.ops import unary_union

from simdata.town.network import read_network
from simdata.town.recipe import NetworkRecipe, get_style
from simdata.town.traffic import PARKED_PREFIX, Simulation, parked_vehicles
from simdata.world import roadside
from simdata.world.geometry import rect, strip
from simdata.world.ground import Parts, plan_ground

OLDTOWN = "town05"  # plan_towns(5) gives the fifth style, oldtown, to town05


@pytest.fixture(scope="module")
def oldtown(towns_dir):
    return read_network(towns_dir / OLDTOWN / "net.net.xml")


def test_parking_lanes_lie_between_the_sidewalk_and_the_driving_lanes(oldtown):
    recipe = get_style("oldtown").network
    normal = oldtown.road_edges()
    with_parking = [e for e in normal if any(oldtown.lanes[ln].is_parking for ln in e.lanes)]
    assert 0.4 * len(normal) <= len(with_parking) <= 0.8 * len(normal)  # parking_fraction 0.6
    for edge in with_parking:
        lanes = sorted((oldtown.lanes[ln] for ln in edge.lanes), key=lambda ln: ln.index)
        assert lanes[0].is_sidewalk and lanes[1].is_parking
        assert all(ln.is_driving for ln in lanes[2:])
        assert lanes[1].width_m == pytest.approx(recipe.parking_width_m)
        assert not lanes[1].is_driving and not lanes[1].is_sidewalk


def test_the_road_surface_covers_the_parking_lanes(oldtown):
    ground = plan_ground(oldtown)
    parking = unary_union([strip(ln.shape, ln.width_m) for ln in oldtown.parking_lanes()])
    assert parking.difference(ground.road).area < 1e-3 * parking.area
    assert parking.intersection(ground.sidewalk).area < 1e-3 * parking.area


def test_parked_cars_stand_on_parking_lanes_apart_and_seeded(oldtown):
    cars = parked_vehicles(oldtown, 0.7, seed=1)
    assert len(cars) > 100
    assert cars == parked_vehicles(oldtown, 0.7, seed=1)
    assert cars != parked_vehicles(oldtown, 0.7, seed=2)
    assert parked_vehicles(oldtown, 0.0, seed=1) == ()
    # share: most spaces taken at 0.7, all at 1.0
    assert len(cars) < len(parked_vehicles(oldtown, 1.0, seed=1))
    parking = unary_union([strip(ln.shape, ln.width_m) for ln in oldtown.parking_lanes()])
    driving = unary_union([strip(ln.shape, ln.width_m) for ln in oldtown.driving_lanes()])
    sidewalk = plan_ground(oldtown).sidewalk
    footprints = [rect(v.center[:2], v.length_m, v.width_m, v.yaw_rad) for v in cars]
    for v, foot in zip(cars, footprints, strict=True):
        assert v.parked and v.speed_mps == 0.0 and v.id.startswith(PARKED_PREFIX)
        assert v.type in ("passenger", "van")
        assert foot.intersection(parking).area > 0.9 * foot.area
        # a parked car leaves the driving lane and the sidewalk (a few cm at a bend)
        assert foot.intersection(driving).area < 0.05 * foot.area
        assert foot.intersection(sidewalk).area < 0.05 * foot.area
    for i, a in enumerate(footprints):
        for b in footprints[i + 1 : i + 20]:
            assert a.intersection(b).area < 1e-6


def test_snapshots_list_the_parked_cars_and_no_traffic_enters_a_parking_lane(towns_dir, oldtown):
    parking = {ln.id for ln in oldtown.parking_lanes()}
    with Simulation(towns_dir / OLDTOWN, seed=4, warmup_s=5.0) as sim:
        sim.add_ego()
        first = [v for v in sim.snapshot().vehicles if v.parked]
        assert first and first == list(sim.parked)
        for _ in range(300):
            snap = sim.step()
            lanes = {sim._sumo.vehicle.getLaneID(v) for v in sim._sumo.vehicle.getIDList()}
            assert not lanes & parking
        assert [v for v in snap.vehicles if v.parked] == first
        assert not any(v.parked for v in snap.vehicles if not v.id.startswith(PARKED_PREFIX))


def test_parking_needs_the_plain_generator():
    with pytest.raises(ValueError, match="parking_fraction 0.5 needs the plain generator"):
        NetworkRecipe(generator="grid", parking_fraction=0.5)
    with pytest.raises(ValueError, match="parking_fraction must be a fraction"):
        NetworkRecipe(generator="plain", layout=get_style("oldtown").network.layout, parking_fraction=1.5)


@pytest.mark.parametrize("town", ["town03", OLDTOWN])
def test_stop_and_yield_signs_stand_beside_the_road(towns_dir, town, monkeypatch):
    # suburb: priority junctions of netgenerate; oldtown: of ours, with parking lanes
    net = read_network(towns_dir / town / "net.net.xml")
    signs = []
    monkeypatch.setattr(roadside, "add_sign", lambda parts, x, y, yaw, cell: signs.append((x, y, cell)))
    roadside._junction_signs(Parts(), net, np.random.default_rng(0))
    assert signs, "no stop or yield sign at any minor approach"
    assert {cell for *_, cell in signs} <= {roadside.SIGN_STOP, roadside.SIGN_YIELD}
    road = plan_ground(net).road
    on_road = [s for s in signs if road.contains(Point(s[0], s[1]).buffer(0.05))]
    assert not on_road, f"{len(on_road)} of {len(signs)} signs stand on the road"


def test_plain_towns_get_their_lights_by_the_speed_rule_not_by_their_parking(towns_dir, oldtown):
    from simdata.town.plainnet import _node_id, plan_streets, signalised

    info = json.loads((towns_dir / OLDTOWN / "town.json").read_text())
    recipe = get_style("oldtown").network
    _, streets = plan_streets(recipe, info["seed"])
    expected = {_node_id(n) for n in signalised(streets, recipe.tls_threshold_kmh)}
    lit = {j for tl in oldtown.traffic_lights.values() for j in tl.junctions}
    assert expected and lit == expected
    # three one-lane 30 km/h streets entering (90 km/h) stay below oldtown's 110 km/h
    assert recipe.tls_threshold_kmh > 3 * recipe.speed_kmh
