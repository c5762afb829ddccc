"""The dataset layer: what a dataset is on disk, and everything that makes, checks or shows one.

- `simdata.dataset.format`: the on-disk format (paths, the episode writer, the reader). Its
  names are re-exported here, so `from simdata.dataset import Dataset` is all a reader of
  datasets (driveguard) needs; importing this package loads no SUMO, shapely or OpenGL.
- `record` steps a town's traffic, renders the ego camera and writes one episode;
  `generate` makes a whole dataset from towns (locally, or on Ray with `distributed`);
  `check` validates one; `view`, `video`, `gallery` and `rrd` show one; `export` writes
  one in Cityscapes' layout.

It stands on the render, world and town layers; only the environments and the commands
stand on it.
"""

from simdata.dataset.format import (
    DEPTH_DIR,
    DEPTH_UNIT_M,
    EPISODE_JSON,
    EPISODES_DIR,
    FORMAT_VERSION,
    FRAME_PNG,
    FRAMES_JSONL,
    INFO_JSON,
    INSTANCES_DIR,
    LABELS_DIR,
    MAX_DEPTH_M,
    READABLE_FORMATS,
    RGB_DIR,
    SPLITS,
    TOWNS_DIR,
    Dataset,
    DatasetInfo,
    EpisodeRef,
    EpisodeWriter,
    default_splits,
    depth_from_png,
    depth_to_png,
    is_complete_episode,
    read_png,
    write_info,
    write_png,
)

__all__ = [
    "DEPTH_DIR",
    "DEPTH_UNIT_M",
    "EPISODE_JSON",
    "EPISODES_DIR",
    "FORMAT_VERSION",
    "FRAME_PNG",
    "FRAMES_JSONL",
    "INFO_JSON",
    "INSTANCES_DIR",
    "LABELS_DIR",
    "MAX_DEPTH_M",
    "READABLE_FORMATS",
    "RGB_DIR",
    "SPLITS",
    "TOWNS_DIR",
    "Dataset",
    "DatasetInfo",
    "EpisodeRef",
    "EpisodeWriter",
    "default_splits",
    "depth_from_png",
    "depth_to_png",
    "is_complete_episode",
    "read_png",
    "write_info",
    "write_png",
]
