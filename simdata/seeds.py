"""Every seed stream of simdata, by name, in one place.

A town, an episode and a frame each have one seed; the streams below derive what each part
of the work draws from, so that no two parts share random numbers and a change to one part
leaves the others' bytes as they were. The derivations are the ones every dataset so far
was made with (changing one changes the bytes of every dataset): plain offsets of the town
seed where SUMO's tools or an integer seed take them, and numpy seed lists elsewhere.

    episode  = dataset seed * 100000 + town index * 1000 + episode index
    frame    = episode seed * 100003 + frame index (the noise of its weather)
"""

from __future__ import annotations

import numpy as np

# offsets of a town's seed, one per part of its world or traffic
ROADSIDE = 17  # what stands along the roads
MOTORWAY = 23  # a highway-env scene's verges, lamps and signs
MATERIALS = 5  # the facades and the texture atlas
PEDESTRIAN_ROUTES = 997  # randomTrips --pedestrians
# stream ids of numpy seed lists [seed, id]
PARKING_SIDES = 29  # which street sides of a plain grid get a parking lane
PARKED_CARS = 31  # which parking spaces hold a car, and which kind
EGO_TURN = 7  # whether the ego is routed through a turn


def town_stream(town_seed: int, offset: int) -> int:
    """The integer seed of one part of a town (offset: ROADSIDE, MOTORWAY, ...)."""
    return town_seed + offset


def vehicle_routes(town_seed: int, kind_index: int) -> int:
    """randomTrips' seed for the routes of vehicle kind `kind_index` (0, 1, ...) of a town."""
    return town_seed + 101 * (kind_index + 1)


def stream(seed: int, stream_id: int) -> np.random.Generator:
    """A generator of the numpy seed list [seed, stream_id] (stream_id: PARKED_CARS, ...)."""
    return np.random.default_rng([seed, stream_id])


def episode_seed(dataset_seed: int, town_index: int, episode_index: int) -> int:
    """The seed of episode `episode_index` of the `town_index`-th town of a dataset."""
    return int(dataset_seed * 100_000 + town_index * 1_000 + episode_index)


def town_weathers(dataset_seed: int, town_index: int) -> np.random.Generator:
    """The generator of the weathers of the episodes of the `town_index`-th town of a dataset."""
    return np.random.default_rng([dataset_seed, town_index])


def frame_seed(episode_seed: int, index: int) -> int:
    """The seed of frame `index` of an episode (or step `index` of an environment)."""
    return episode_seed * 100003 + index
