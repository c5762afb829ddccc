"""Traffic: a simulated minute in the downtown town, with an ego that keeps driving."""

from __future__ import annotations

import math

import pytest

from simdata.snapshot import yaw_from_sumo_angle
from simdata.town.traffic import Simulation

STEPS = 600  # one minute at 0.1 s


@pytest.fixture(scope="module")
def minute(towns_dir):
    """Snapshots of one simulated minute, after a 30 s warm-up."""
    with Simulation(towns_dir / "town01", seed=3, warmup_s=30.0) as sim:
        sim.add_ego()
        first = sim.snapshot()
        snaps = [first] + [sim.step() for _ in range(STEPS)]
    return snaps


def test_compass_angle_to_yaw():
    assert yaw_from_sumo_angle(0.0) == pytest.approx(math.pi / 2)  # north
    assert yaw_from_sumo_angle(90.0) == pytest.approx(0.0)  # east


def test_vehicles_and_persons_move(minute):
    first, last = minute[0], minute[-1]
    assert len(first.vehicles) > 10 and len(first.persons) > 10
    before = {v.id: v.center for v in first.vehicles}
    moved = [v for v in last.vehicles if v.id in before and math.dist(v.center, before[v.id]) > 20]
    assert len(moved) >= 5
    start = {p.id: p.position for p in first.persons}
    walked = [p for p in last.persons if p.id in start and math.dist(p.position, start[p.id]) > 20]
    assert len(walked) >= 5
    assert {v.type for snap in minute for v in snap.vehicles} >= {"passenger", "van"}


def test_traffic_lights_change(minute):
    assert minute[0].lights
    changed = {tls for a, b in zip(minute, minute[1:]) for tls in a.lights if a.lights[tls] != b.lights[tls]}
    assert len(changed) >= len(minute[0].lights) // 2
    states = {c for snap in minute for s in snap.lights.values() for c in s}
    assert {"r", "G"} <= states or {"r", "g"} <= states


def test_ego_pose_is_continuous_and_keeps_moving(minute):
    egos = [s.ego for s in minute]
    assert all(e is not None for e in egos)
    steps = [math.dist(a.center, b.center) for a, b in zip(egos, egos[1:])]
    # 0.1 s steps: no jump beyond what 25 m/s would cover (a teleport or a lane jump)
    assert max(steps) < 2.5
    assert sum(steps) > 60.0  # it drove, downtown, with a light every 130 m
    yaw_steps = [abs(math.remainder(b.yaw_rad - a.yaw_rad, math.tau)) for a, b in zip(egos, egos[1:])]
    assert max(yaw_steps) < 0.6


def _longest_stop_s(speeds, dt=0.1):
    longest = still = 0
    for speed in speeds:
        still = still + 1 if speed < 0.1 else 0
        longest = max(longest, still)
    return longest * dt


@pytest.mark.slow
@pytest.mark.parametrize("town", ["town01", "town05"])
def test_ego_keeps_driving_for_ten_minutes(towns_dir, town):
    """Routes are a few edges long: the ego must get new destinations again and again."""
    with Simulation(towns_dir / town, seed=5, warmup_s=30.0) as sim:
        sim.add_ego()
        egos = [sim.step().ego for _ in range(6000)]
    assert all(e is not None for e in egos)
    assert sum(math.dist(a.center, b.center) for a, b in zip(egos, egos[1:])) > 1500.0
    assert _longest_stop_s(e.speed_mps for e in egos) < 100.0  # at most a long red


def test_box_centre_is_half_a_length_behind_the_front_bumper(towns_dir):
    import libsumo

    with Simulation(towns_dir / "town01", seed=1, warmup_s=20.0) as sim:
        snap = sim.step()
        for v in snap.vehicles[:10]:
            fx, fy = libsumo.vehicle.getPosition(v.id)
            assert math.dist((fx, fy), v.center[:2]) == pytest.approx(v.length_m / 2, abs=1e-6)
            ahead = (v.center[0] + math.cos(v.yaw_rad), v.center[1] + math.sin(v.yaw_rad))
            assert math.dist(ahead, (fx, fy)) < math.dist(v.center[:2], (fx, fy))
            assert v.center[2] == pytest.approx(v.height_m / 2)


def test_one_simulation_at_a_time_and_closed_ones_refuse(towns_dir):
    sim = Simulation(towns_dir / "town05", seed=0)
    try:
        with pytest.raises(RuntimeError, match="already running"):
            Simulation(towns_dir / "town05")
    finally:
        sim.close()
    sim.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        sim.step()


def test_same_seed_same_traffic(towns_dir):
    runs = []
    for _ in range(2):
        with Simulation(towns_dir / "town05", seed=7, warmup_s=10.0) as sim:
            sim.add_ego()
            runs.append([sim.step() for _ in range(50)][-1])
    assert runs[0] == runs[1]


def test_not_a_town_folder_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a built town"):
        Simulation(tmp_path)


def test_a_vehicle_already_driving_can_be_chosen_as_ego(towns_dir):
    with Simulation(towns_dir / "town01", seed=2, warmup_s=20.0) as sim:
        chosen = sim.snapshot().vehicles[0].id
        assert sim.choose_ego(chosen) == chosen
        egos = [sim.step().ego for _ in range(300)]
        assert all(e is not None and e.id == chosen for e in egos)
        with pytest.raises(ValueError, match="'nobody' is not in the simulation"):
            sim.choose_ego("nobody")


def test_a_town_is_populated_from_the_first_step_and_keeps_its_population(towns_dir):
    from simdata.town.network import read_network

    net = read_network(towns_dir / "town01" / "net.net.xml")
    with Simulation(towns_dir / "town01", seed=2, warmup_s=1.0, vehicles_per_lane_km=10.0) as sim:
        lane_km = (
            sum(
                lane.length_m
                for e in sim._ego_edges()
                for lane in map(net.lanes.get, net.edges[e].lanes)
                if lane.is_driving
            )
            / 1000.0
        )
        placed = [v for v in sim.snapshot().vehicles if v.id.startswith("town.")]
        # most of them find room on the first step; the rest wait for a gap
        assert 0.6 * 10.0 * lane_km <= len(placed) <= 10.0 * lane_km + 1
        assert {v.type for v in placed} >= {"passenger", "van"}
        sim.drive(90.0)  # longer than most of their first trips: they get new destinations
        kept = {v.id for v in sim.snapshot().vehicles} & {v.id for v in placed}
        assert len(kept) >= 0.8 * len(placed)
    with Simulation(towns_dir / "town01", seed=2, warmup_s=1.0, vehicles_per_lane_km=0.0) as sim:
        assert not [v for v in sim.snapshot().vehicles if v.id.startswith("town.")]
    with pytest.raises(ValueError, match="vehicles_per_lane_km must be >= 0"):
        Simulation(towns_dir / "town01", vehicles_per_lane_km=-1.0)


def test_the_ego_can_be_routed_through_a_turn_and_sees_the_next_light(towns_dir):
    with Simulation(towns_dir / "town01", seed=3, warmup_s=5.0, vehicles_per_lane_km=0.0) as sim:
        sim.add_ego()
        sim.drive(3.0)
        while sim.snapshot().ego is not None and sim._sumo.vehicle.getRoadID(sim.ego_id).startswith(":"):
            sim.drive(0.1)
        assert sim.route_ego_through_turn()
        route = list(sim._sumo.vehicle.getRoute(sim.ego_id))
        here = sim._sumo.vehicle.getRoadID(sim.ego_id)
        turn = route[route.index(here) + 1]
        a, b = (sim.network.lanes[sim.network.edges[e].lanes[-1]].shape for e in (here, turn))
        change = math.degrees(
            math.atan2(b[1][1] - b[0][1], b[1][0] - b[0][0])
            - math.atan2(a[-1][1] - a[-2][1], a[-1][0] - a[-2][0])
        )
        assert 45 < abs((change + 180) % 360 - 180) < 135
        light = sim.ego_next_light()  # town01 is a signalised grid
        assert light is None or (light["distance_m"] >= 0 and isinstance(light["state"], str))
        assert sim.ego_to_junction_m() >= 0
