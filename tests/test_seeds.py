"""The seed streams of simdata.seeds: distinct by construction, and what datasets were made with."""

from simdata import seeds


def test_no_two_parts_of_a_town_share_a_stream():
    offsets = [seeds.ROADSIDE, seeds.MOTORWAY, seeds.MATERIALS, seeds.PEDESTRIAN_ROUTES]
    routes = [seeds.vehicle_routes(0, k) for k in range(6)]  # passenger .. bicycle
    assert len(set(offsets + routes)) == len(offsets + routes)
    stream_ids = [seeds.PARKING_SIDES, seeds.PARKED_CARS, seeds.EGO_TURN]
    assert len(set(stream_ids)) == len(stream_ids)


def test_episode_and_frame_seeds_are_distinct_over_a_large_dataset():
    episodes = {seeds.episode_seed(3, t, e) for t in range(50) for e in range(100)}
    assert len(episodes) == 50 * 100
    frames = {seeds.frame_seed(s, i) for s in list(episodes)[:200] for i in range(480)}
    assert len(frames) == 200 * 480


def test_streams_are_reproducible_and_differ():
    a = seeds.stream(5, seeds.PARKED_CARS).random(4)
    assert (a == seeds.stream(5, seeds.PARKED_CARS).random(4)).all()
    assert not (a == seeds.stream(5, seeds.EGO_TURN).random(4)).any()
