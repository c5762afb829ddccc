"""`simdata view --rerun`: a dataset or one episode as a Rerun recording (.rrd).

Per episode, under `TOWN/EPISODE/`, on the timelines `frame` (the frame index) and
`sim_time` (seconds of SUMO time):
- `world`: the town's roads, sidewalks and junctions (static, the world frame: x east, y
  north, z up, metres), the ego's whole path, and `world/actors`: each annotated actor's 3D
  box with its class (CARLA's colour) and id;
- `world/camera`: the camera pose per frame and its pinhole (K, OpenGL axes as rendered),
  with `rgb` (the PNG as stored), `labels` (a segmentation image with CARLA's class names
  and colours), `depth` (metres) and `instances` (format v2) under it;
- `weather/NAME`: each weather parameter as a time series, and `ego/speed_mps`.

rerun-sdk is an optional extra (`pip install -e '.[rerun]'`); nothing else imports it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simdata import classes
from simdata.dataset import DEPTH_DIR, DEPTH_UNIT_M, FRAME_PNG, RGB_DIR, Dataset, EpisodeRef

APPLICATION_ID = "simdata"
WEATHER_SERIES = (
    "cloudiness",
    "precipitation",
    "wetness",
    "fog_density",
    "sun_altitude_angle",
)


def _rerun():
    try:
        import rerun as rr  # noqa: PLC0415 - the optional extra
    except ImportError:
        raise ImportError("--rerun needs the Rerun SDK: pip install -e '.[rerun]' (rerun-sdk)") from None
    return rr


def _log_town(rr, rec, prefix: str, root: Path, town: str) -> None:
    from simdata.dataset.view import town_roads  # noqa: PLC0415 - reads SUMO or highway-env roads

    roads, walks, junctions = town_roads(root, town)

    def strips(shapes):
        return [np.column_stack([np.asarray(s)[:, :2], np.zeros(len(s))]) for s in shapes]

    # drawn as ribbons as wide as the lanes, in muted greys (the camera images carry CARLA's colours)
    for name, lanes, colour in (("roads", roads, (95, 95, 100)), ("sidewalks", walks, (175, 170, 180))):
        if lanes:
            line = rr.LineStrips3D(
                strips([s for s, _ in lanes]), radii=[w / 2 for _, w in lanes], colors=colour
            )
            rec.log(f"{prefix}/world/{name}", line, static=True)
    if junctions:
        loops = [np.vstack([p, p[:1]]) for p in (np.asarray(j)[:, :2] for j in junctions)]
        rec.log(
            f"{prefix}/world/junctions", rr.LineStrips3D(strips(loops), colors=(95, 95, 100)), static=True
        )


def _blueprint(prefix: str):
    """The viewer's layout for one episode: the world in 3D beside the camera's layers, the
    weather and the ego's speed under them."""
    import rerun.blueprint as rrb  # noqa: PLC0415 - rerun is an optional extra

    camera = f"{prefix}/world/camera"
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(name="world", origin=prefix, contents=[f"{prefix}/world/**"]),
                rrb.Vertical(
                    rrb.Spatial2DView(name="rgb", origin=camera, contents=[f"{camera}/rgb"]),
                    rrb.Spatial2DView(name="labels", origin=camera, contents=[f"{camera}/labels"]),
                    rrb.Spatial2DView(name="depth", origin=camera, contents=[f"{camera}/depth"]),
                ),
                column_shares=[3, 2],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(name="weather", origin=f"{prefix}/weather"),
                rrb.TimeSeriesView(name="ego speed (m/s)", origin=f"{prefix}/ego"),
            ),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=True,
    )


def _log_episode(rr, rec, root: Path, episode: EpisodeRef, info) -> int:
    prefix = episode.key
    frames = Dataset.frames_meta(episode)
    cam = info.camera
    rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_town(rr, rec, prefix, root, episode.town)
    path = np.array([f["ego"]["center"] for f in frames], dtype=np.float64)
    rec.log(f"{prefix}/world/ego_path", rr.LineStrips3D([path], colors=[255, 200, 0]), static=True)
    rec.log(
        f"{prefix}/world/camera",
        rr.Pinhole(
            image_from_camera=np.asarray(cam["K"]),
            resolution=[cam["width"], cam["height"]],
            camera_xyz=rr.ViewCoordinates.RUB,  # the renderer's OpenGL camera: x right, y up, looking down -z
        ),
        static=True,
    )
    class_ids = {c.name: c.id for c in classes.CLASSES}
    t0 = frames[0]["sim_time_s"]
    for index, meta in enumerate(frames):
        rec.set_time("frame", sequence=index)
        rec.set_time("sim_time", duration=meta["sim_time_s"] - t0)
        pose = np.asarray(meta["camera_pose"], dtype=np.float64)
        rec.log(f"{prefix}/world/camera", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
        name = FRAME_PNG.format(index=index)
        rec.log(f"{prefix}/world/camera/rgb", rr.EncodedImage(path=episode.path / RGB_DIR / name))
        rec.log(
            f"{prefix}/world/camera/depth",
            rr.EncodedDepthImage((episode.path / DEPTH_DIR / name).read_bytes(), meter=1.0 / DEPTH_UNIT_M),
        )
        layers = ("labels", "instances") if episode.format_version >= 2 else ("labels",)
        frame = Dataset.load_frame(episode, index, layers)
        rec.log(f"{prefix}/world/camera/labels", rr.SegmentationImage(frame["labels"]))
        if "instances" in frame:
            rec.log(f"{prefix}/world/camera/instances", rr.SegmentationImage(frame["instances"]))
        actors = meta["actors"]
        if actors:
            boxes = [a["box3d"] for a in actors]
            rec.log(
                f"{prefix}/world/actors",
                rr.Boxes3D(
                    centers=[b["center"] for b in boxes],
                    sizes=[b["size"] for b in boxes],
                    rotation_axis_angles=[
                        rr.RotationAxisAngle(axis=[0, 0, 1], radians=b["yaw"]) for b in boxes
                    ],
                    class_ids=[class_ids[a["class"]] for a in actors],
                    labels=[a["id"] for a in actors],
                    show_labels=False,
                ),
            )
        else:
            rec.log(f"{prefix}/world/actors", rr.Clear(recursive=False))
        for key in WEATHER_SERIES:
            rec.log(f"{prefix}/weather/{key}", rr.Scalars(meta["weather"][key]))
        rec.log(f"{prefix}/ego/speed_mps", rr.Scalars(meta["ego"]["speed_mps"]))
    return len(frames)


def write_recording(root: str | Path, out: str | Path, episode: str | None = None) -> dict[str, int]:
    """Write the dataset at `root` (or only `episode` = TOWN/EPISODE) to the .rrd file `out`.

    The file is written under a temporary name and renamed when complete. Returns the
    frames logged per episode key."""
    rr = _rerun()
    root, out = Path(root), Path(out)
    if out.suffix != ".rrd":
        raise ValueError(f"a Rerun recording is a .rrd file, got {out}; e.g. --out {out.with_suffix('.rrd')}")
    dataset = Dataset(root)
    episodes = dataset.episodes()
    if episode is not None:
        episodes = [e for e in episodes if e.key == episode]
        if not episodes:
            keys = ", ".join(e.key for e in dataset.episodes()[:8])
            raise ValueError(f"no episode {episode!r} in {root}; episodes look like {keys}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{root.resolve().name}/{episode or 'all'}")
    logged = {}
    try:
        rec.save(tmp, default_blueprint=_blueprint(episodes[0].key) if episodes else None)
        rec.log(
            "/",
            rr.AnnotationContext([(c.id, c.name, c.rgb) for c in classes.CLASSES]),
            static=True,
        )
        for ep in episodes:
            logged[ep.key] = _log_episode(rr, rec, root, ep, dataset.info)
        rec.flush()
        rec.disconnect()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out)
    return logged
