"""Every seed stream of driveguard, by name, in one place (as simdata.seeds is simdata's).

A run's seed (TrainConfig.seed, ...) gives its weights, crops and attacks; the streams below
are what each other part draws, so no two share random numbers. The derivations are the
ones every run and result so far was made with: offsets of the run's seed where a dataset
reader takes an integer seed, and numpy seed lists [seed, id] elsewhere.
"""

from __future__ import annotations

import numpy as np

# offsets of a run's seed, for the val frames each part attacks
VAL_ATTACKS = 1  # the detector's, calibration's and evaluation's filter-tuning val frames
TRAIN_VALIDATION = 999  # the restorer's validation during training
TEMPORAL_DEMO = 7  # evaluation's frame that only the temporal model can fill
# stream ids of numpy seed lists [seed, id]
STREAM_ATTACK = 0  # `driveguard restore --attack`: the one attack of the stream
STREAM_NOISE = 1  # ... and the noise drawn for each frame
GUARD_ATTACKS = 7  # AttackObservation: the attack of each episode
DETECT_BATCHES = 11  # the detector's training batches ([seed, step, 11])
DETECT_KINDS = 31  # the detector's per-kind AUROC frames


def offset(seed: int, stream: int) -> int:
    """The integer seed of one part of a run (stream: VAL_ATTACKS, ...)."""
    return seed + stream


def stream(seed: int, stream_id: int) -> np.random.Generator:
    """A generator of the numpy seed list [seed, stream_id] (stream_id: STREAM_ATTACK, ...)."""
    return np.random.default_rng([seed, stream_id])


def detect_batch(seed: int, step: int) -> np.random.Generator:
    """The generator of the attacks of the detector's training batch `step`."""
    return np.random.default_rng([seed, step, DETECT_BATCHES])
