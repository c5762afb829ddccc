"""The network model agrees with sumolib: lanes, junction polygons, crossings, stop lines."""

from __future__ import annotations

import numpy as np
import pytest
import sumolib

from simdata.town.build import NET_FILE
from simdata.town.network import read_network


@pytest.fixture(scope="module", params=["town01", "town05"])
def nets(request, towns_dir):
    path = towns_dir / request.param / NET_FILE
    return read_network(path), sumolib.net.readNet(
        str(path), withInternal=True, withPedestrianConnections=True
    )


def test_lanes_are_where_sumolib_says(nets):
    model, ref = nets
    ref_lanes = {ln.getID(): ln for e in ref.getEdges(withInternal=True) for ln in e.getLanes()}
    assert set(model.lanes) == set(ref_lanes)
    for lane_id, lane in model.lanes.items():
        np.testing.assert_allclose(lane.shape, np.array(ref_lanes[lane_id].getShape())[:, :2])
        assert lane.width_m == pytest.approx(ref_lanes[lane_id].getWidth())
        assert lane.speed_mps == pytest.approx(ref_lanes[lane_id].getSpeed())


def test_junction_polygons_are_where_sumolib_says(nets):
    model, ref = nets
    for node in ref.getNodes():
        if node.getType() == "internal":
            continue
        np.testing.assert_allclose(model.junctions[node.getID()].polygon, np.array(node.getShape())[:, :2])


def test_edge_functions_and_pedestrian_areas(nets):
    model, ref = nets
    for function in ("crossing", "walkingarea", "internal"):
        expected = {e.getID() for e in ref.getEdges(withInternal=True) if e.getFunction() == function}
        assert {e.id for e in model.edges_with(function)} == expected
    assert set(model.crossings) == {e.id for e in model.edges_with("crossing")}
    for crossing in model.crossings.values():
        assert crossing.crosses, crossing.id
        assert all(model.edges[e].function == "normal" for e in crossing.crosses)
    # sidewalks are pedestrian-only lanes at index 0 (the kerb side)
    assert all(lane.index == 0 for lane in model.sidewalk_lanes())


def test_stop_lines_sit_across_the_lane_end(nets):
    model, ref = nets
    assert model.stop_lines
    for stop in model.stop_lines:
        lane = ref.getLane(stop.lane)
        end = np.array(lane.getShape()[-1][:2])
        np.testing.assert_allclose(stop.centre, end, atol=1e-9)
        assert np.linalg.norm(stop.left - stop.right) == pytest.approx(lane.getWidth())
        direction = end - np.array(lane.getShape()[-2][:2])
        assert abs(np.dot(stop.left - stop.right, direction)) < 1e-6  # perpendicular
        assert stop.junction == lane.getEdge().getToNode().getID()


def test_traffic_light_links_match_sumolib(nets):
    model, ref = nets
    assert set(model.traffic_lights) == {tl.getID() for tl in ref.getTrafficLights()}
    for tl in ref.getTrafficLights():
        expected = {(i, a.getID(), b.getID()) for a, b, i in tl.getConnections()}
        links = model.traffic_lights[tl.getID()].links
        assert {(link.index, link.from_lane, link.to_lane) for link in links} == expected
    controlled = [s for s in model.stop_lines if s.tls]
    assert controlled
    for stop in controlled:
        tl = model.traffic_lights[stop.tls]
        assert set(stop.link_indices) <= {link.index for link in tl.links if link.from_lane == stop.lane}


def test_reading_a_file_that_is_not_a_network_fails_clearly(tmp_path):
    bad = tmp_path / "x.net.xml"
    bad.write_text("<net></net>")
    with pytest.raises(ValueError, match="x.net.xml is not a readable SUMO network"):
        read_network(bad)
    bad.write_text('<net version="1.20"></net>')
    with pytest.raises(ValueError, match="no road edges"):
        read_network(bad)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_network(tmp_path / "missing.net.xml")
