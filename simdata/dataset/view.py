"""`simdata view`: an H.264 MP4 of an episode (RGB | labels | depth, weather written on it) and an
HTML page for a whole dataset that opens in a browser with no server."""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from simdata.dataset import SPLITS, TOWNS_DIR, Dataset, EpisodeRef
from simdata.dataset.check import STREET_LINES, Report, check_dataset, format_report
from simdata.dataset.panels import panel
from simdata.dataset.video import VideoWriter
from simdata.town.info import read_town

VIEW_DIR = "view"
VIDEO_WIDTH = 768  # px on the page: RGB | labels | depth, each 256 wide
PATH_COLOURS = [
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
]


def _weather_text(weather: dict[str, float], t_s: float) -> str:
    return (
        f"t {t_s:5.1f}s  cloud {weather['cloudiness']:3.0f}  rain {weather['precipitation']:3.0f}  "
        f"wet {weather['wetness']:3.0f}  fog {weather['fog_density']:3.0f}  "
        f"sun {weather['sun_altitude_angle']:4.0f}"
    )


def write_video(episode: EpisodeRef, path: Path, fps: float) -> Path:
    """An H.264 MP4 of the episode: RGB | colourised labels | depth, weather written on top."""
    frames = Dataset.frames_meta(episode)
    h = Dataset.load_frame(episode, 0)["labels"].shape[0]
    scale = max(0.35, h / 640)
    with VideoWriter(path, fps) as video:
        t0 = frames[0]["sim_time_s"]
        for index, meta in enumerate(frames):
            f = Dataset.load_frame(episode, index)
            img = np.ascontiguousarray(panel(f["rgb"], f["labels"], f["depth"]))
            text = _weather_text(meta["weather"], meta["sim_time_s"] - t0)
            (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
            img[: th + base + 8, : tw + 12] //= 3  # a dark band keeps the text readable on any frame
            cv2.putText(
                img, text, (6, th + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA
            )
            video.write(img)
    return path


def _png64(rgb: np.ndarray, fmt: str = ".png") -> str:
    ok, data = cv2.imencode(fmt, np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:
        raise RuntimeError("could not encode an image for the page")
    mime = "image/png" if fmt == ".png" else "image/jpeg"
    return f"data:{mime};base64,{base64.b64encode(data.tobytes()).decode()}"


def town_roads(root: Path, town: str) -> tuple[list, list, list]:
    """A dataset town's driving lanes and sidewalks as (centre line (N, 2+), width m), and its
    junction polygons, in the world frame (a SUMO town or a highway-env scene)."""
    from simdata.world.kinds import kind_of  # noqa: PLC0415 - the page loads no 3D world until it draws a map

    folder = root / TOWNS_DIR / town
    return kind_of(read_town(folder)).roads(folder)


def town_map(root: Path, town: str, episodes: list[EpisodeRef], size_px: int = 420) -> np.ndarray:
    """A top-down map: roads grey, sidewalks light, each episode's ego path in its colour."""
    roads, walks, junctions = town_roads(root, town)
    points = np.vstack(
        [np.asarray(c)[:, :2] for c, _ in roads + walks] + [np.asarray(j)[:, :2] for j in junctions]
    )
    xmin, ymin = points.min(axis=0)
    xmax, ymax = points.max(axis=0)
    scale = (size_px - 20) / max(xmax - xmin, ymax - ymin, 1.0)
    img = np.full((size_px, size_px, 3), (235, 240, 230), np.uint8)
    # centred: a motorway is a long thin town
    ox = (size_px - (xmax - xmin) * scale) / 2.0
    oy = (size_px - (ymax - ymin) * scale) / 2.0

    def px(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)[:, :2]
        return np.column_stack(
            [ox + (p[:, 0] - xmin) * scale, size_px - oy - (p[:, 1] - ymin) * scale]
        ).astype(np.int32)

    for shape, width in walks:
        cv2.polylines(img, [px(shape)], False, (205, 200, 210), max(1, int(width * scale)))
    for shape, width in roads:
        cv2.polylines(img, [px(shape)], False, (120, 120, 125), max(1, int(width * scale)))
    for polygon in junctions:
        cv2.fillPoly(img, [px(polygon)], (120, 120, 125))
    for k, episode in enumerate(episodes):
        path = np.array([f["ego"]["center"][:2] for f in Dataset.frames_meta(episode)])
        colour = PATH_COLOURS[k % len(PATH_COLOURS)]
        cv2.polylines(img, [px(path)], False, colour, 3, cv2.LINE_AA)
        cv2.circle(img, tuple(int(v) for v in px(path[:1])[0]), 5, colour, -1, cv2.LINE_AA)
    return img


def _timeline_svg(frames: list[dict[str, Any]], width: int = 260, height: int = 60) -> str:
    """Cloudiness, rain, fog and sun altitude across an episode, as a small inline SVG."""
    series = {
        "cloudiness": ("#888", 0, 100),
        "precipitation": ("#2a6ad8", 0, 100),
        "fog_density": ("#9b59b6", 0, 100),
        "sun_altitude_angle": ("#e0a010", -90, 90),
    }
    n = max(len(frames) - 1, 1)
    lines = []
    for key, (colour, lo, hi) in series.items():
        pts = " ".join(
            f"{i * width / n:.1f},{height - (f['weather'][key] - lo) / (hi - lo) * height:.1f}"
            for i, f in enumerate(frames)
        )
        lines.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{pts}"/>')
    return (
        f'<svg width="{width}" height="{height}" viewBox="0 0 {width} {height}">'
        f'<rect width="{width}" height="{height}" fill="#f6f6f6"/>{"".join(lines)}</svg>'
    )


def write_page(root: Path, report: Report, videos: dict[str, str], path: Path) -> Path:
    dataset = Dataset(root)
    info = dataset.info
    parts = [
        f"<!doctype html><meta charset='utf-8'><title>{html.escape(root.name)} — simdata dataset</title>",
        "<style>body{font-family:sans-serif;margin:24px;color:#222}h2{margin-top:32px}"
        "table{border-collapse:collapse}td,th{padding:3px 8px;border-bottom:1px solid #ddd;text-align:left}"
        ".ep{display:inline-block;vertical-align:top;margin:6px 12px 6px 0}.ep img,.ep video{display:block}"
        ".legend span{display:inline-block;width:12px;height:12px;margin:0 4px 0 10px}</style>",
        f"<h1>Dataset {html.escape(root.name)}</h1>",
        f"<p>format v{info.format_version}, simdata {html.escape(info.generator_version)}, "
        f"{info.camera['width']}x{info.camera['height']} at {info.fps:g} fps. "
        + " · ".join(
            f"{s}: {', '.join(t) or '—'} ({report.frames.get(s, 0)} frames)"
            for s in SPLITS
            if (t := info.splits.get(s)) is not None
        )
        + "</p>",
        "<p class='legend'>weather lines: <span style='background:#888'></span>cloudiness"
        "<span style='background:#2a6ad8'></span>rain<span style='background:#9b59b6'></span>fog"
        "<span style='background:#e0a010'></span>sun altitude</p>",
    ]
    if report.problems:
        parts.append(f"<p style='color:#b00'>{len(report.problems)} problem(s) found by simdata check.</p>")
    parts.append(
        "<h2>Class pixels per split</h2><table><tr><th>class</th>"
        + "".join(f"<th>{s}</th>" for s in report.class_share)
        + "</tr>"
    )
    names = sorted(
        {n for share in report.class_share.values() for n in share},
        key=lambda n: -max(s.get(n, 0) for s in report.class_share.values()),
    )
    for name in names:
        parts.append(
            f"<tr><td>{name}</td>"
            + "".join(f"<td>{100 * s.get(name, 0):.2f}%</td>" for s in report.class_share.values())
            + "</tr>"
        )
    parts.append("</table>")
    # the street figures of `simdata check`: classes in every split, near vehicles, the drive, types
    parts.extend(
        f"<p>{html.escape(line)}</p>"
        for line in format_report(report).splitlines()
        if line.startswith(STREET_LINES)
    )
    for town in dataset.towns:
        episodes = dataset.episodes(town=town)
        split = info.split_of(town)
        parts.append(
            f"<h2>{town} ({split})</h2><div class='ep'><img src='{_png64(town_map(root, town, episodes))}'"
            " alt='map'></div>"
        )
        for k, episode in enumerate(episodes):
            frames = Dataset.frames_meta(episode)
            meta = Dataset.episode_meta(episode)
            weather = meta["weather"]
            label = (
                "dynamic" + (f" from {weather['start_preset']}" if weather.get("start_preset") else "")
                if weather["kind"] == "dynamic"
                else weather["preset"]
            )
            colour = "#{:02x}{:02x}{:02x}".format(*PATH_COLOURS[k % len(PATH_COLOURS)])
            middle = Dataset.load_frame(episode, episode.n_frames // 2)
            poster = _png64(panel(middle["rgb"], middle["labels"], middle["depth"]), ".jpg")
            shown = (
                f"<video src='{html.escape(videos[episode.key])}' poster='{poster}' width='{VIDEO_WIDTH}' "
                "controls autoplay muted loop playsinline preload='metadata' "
                f"title='{episode.key}: RGB | labels | depth'>"
                "</video>"
            )
            parts.append(
                f"<div class='ep'><b style='color:{colour}'>{episode.name}</b> · {label} · "
                f"{episode.n_frames} frames<br>{shown}{_timeline_svg(frames)}</div>"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path


def view(root: str | Path, episode: str | None = None, out: str | Path | None = None) -> dict[str, Path]:
    """Write the dataset page and an MP4 per episode (or only the one `episode` = TOWN/EPISODE)."""
    root = Path(root)
    dataset = Dataset(root)
    target = Path(out) if out else root / VIEW_DIR
    if target.is_file() and not (episode is not None and target.suffix == ".mp4"):
        raise NotADirectoryError(f"{target} is a file; give a folder to --out (or FILE.mp4 with --episode)")
    if episode is not None:
        match = [e for e in dataset.episodes() if e.key == episode]
        if not match:
            keys = ", ".join(e.key for e in dataset.episodes()[:8])
            raise ValueError(f"no episode {episode!r} in {root}; episodes look like {keys}")
        path = target if target.suffix == ".mp4" else target / f"{match[0].town}_{match[0].name}.mp4"
        return {"video": write_video(match[0], path, dataset.info.fps)}
    videos, written = {}, {}
    for ep in dataset.episodes():
        path = write_video(ep, target / f"{ep.town}_{ep.name}.mp4", dataset.info.fps)
        videos[ep.key], written[ep.key] = path.name, path
    written["page"] = write_page(root, check_dataset(root), videos, target / "index.html")
    return written
