"""`driveguard eval`: every method on the test town at levels 0-4, in the paper's Table 2 layout.

Methods: the attacked frame as it is (unguarded), the classic filters (parameters chosen
on the val town), and every trained restorer given. For each, per level: MSE, PSNR, SSIM
and the share of colour kept per frame, averaged; and the segmentation model's pixel
accuracy and mean IoU from one confusion matrix over all the level's frames.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

from driveguard import plots, seeds
from driveguard.data import RestorationFrames, evaluation_frames
from driveguard.degrade import DEFAULT_PROFILE, Attack, get_profile
from driveguard.detect import detection_report, format_detection, load_detector
from driveguard.detect import predict as detect_predict
from driveguard.filters import choose_parameters, filter_names, get_filter
from driveguard.loop import pick_device
from driveguard.metrics import Confusion, image_metrics, relative_drop, with_chroma
from driveguard.segment import load_segnet, predict
from driveguard.train import load_restorer
from simdata.classes import CLASSES, colorize

LEVELS = (0, 1, 2, 3, 4)
METRICS = ("mse", "psnr", "ssim", "pixel_accuracy", "miou")
# per frame, averaged over a level: METRICS' first three and the share of colour kept
# (driveguard.metrics.colour_kept; 1 is best, so not among the metrics a method wins on)
IMAGE_METRICS = ("mse", "psnr", "ssim", "colour")
REPORTED = (*METRICS, "colour")  # the means over levels 1-4 and the CSV's columns
# rows that are a restorer itself under other conditions, not rival methods: restored only
# where the detector flags the frame, and its output with the clean frame's chroma put back
GATED = " gated"
CLEAN_CHROMA = " + clean chroma"
VARIANTS = (GATED, CLEAN_CHROMA)

# The paper's Table 2 (its own data: Cityscapes and CARLA, averaged over its noise levels;
# segmentation on CARLA): MSE, PSNR, SSIM, pixel accuracy, IoU. Shown beside ours for reference.
PAPER_TABLE2 = {
    "SCAE(SSIM-MSE)": (0.001609809, 28.88083292, 0.809236498, 0.614963399, 0.262517246),
    "STAE(SSIM-MSE)": (0.001590869, 29.01536878, 0.834861451, 0.679464035, 0.302267252),
    "AE(MSE)": (0.002378508, 26.85623264, 0.741865986, 0.529475664, 0.20174148),
    "SCAE(MSE)": (0.001650406, 28.64276771, 0.786420672, 0.570991854, 0.243014075),
    "SCAE(SSIM)": (0.001912629, 28.2089766, 0.816084715, 0.611822439, 0.256787356),
    "bilateral": (0.027107959, 25.35342745, 0.488412969, 0.545451794, 0.199243602),
    "median": (0.002277899, 28.1580106, 0.747806808, 0.5278731, 0.248135077),
}
TILE = (256, 128)  # grid tiles, W x H


def choose_profile(runs: list[str], trained_under: list[str], attacks: str | None, cross: bool) -> str:
    """The attack profile to evaluate under: the one the restorers were trained under.

    Restorers trained under different profiles, or a profile other than theirs, are refused
    unless `cross` says that comparing across profiles is meant."""
    if attacks is not None:
        get_profile(attacks)
    profiles = sorted(set(trained_under))
    if len(profiles) > 1 and not cross:
        listing = ", ".join(f"{r} ({p})" for r, p in zip(runs, trained_under))
        raise ValueError(
            f"the restorers were trained under different attack profiles: {listing}; evaluate them "
            "apart, or pass --cross-profile with --attacks to compare them under one"
        )
    chosen = attacks or (profiles[0] if profiles else DEFAULT_PROFILE)
    mismatch = [f"{r} ({p})" for r, p in zip(runs, trained_under) if p != chosen]
    if mismatch and not cross:
        raise ValueError(
            f"--attacks {chosen} differs from the profile these restorers were trained under: "
            f"{', '.join(mismatch)}; drop --attacks, or pass --cross-profile to evaluate across profiles"
        )
    return chosen


def _image(t: torch.Tensor) -> np.ndarray:
    return t.numpy().transpose(1, 2, 0)


def evaluate(
    data: str,
    runs: list[str],
    seg_run: str,
    out: str,
    *,
    frames: int = 40,
    seed: int = 0,
    device: str = "auto",
    attacks: str | None = None,
    cross_profile: bool = False,
    progress: bool = False,
    detector: str | None = None,
    clean_chroma: bool = False,
    filters: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Evaluate and write table.md, results.json, results.csv and grid.png into `out`.

    The attacks are the profile the restorers were trained under (see choose_profile). With
    a `detector` run, each restorer also gets a gated row (restore only the frames the
    detector flags) and the report an attack-detection section. With `clean_chroma`, each
    restorer also gets a row of its output's luma with the clean frame's chroma: how much
    of what segmentation loses on its output is colour. `filters`: the classic filters
    compared (None: all of driveguard.filters.FILTERS; the paper's Table 2 has median and
    bilateral)."""
    wanted = filter_names(filters)  # before any model is loaded
    dev = pick_device(device)
    segnet = load_segnet(seg_run, dev)
    loaded = [load_restorer(Path(r), dev) for r in runs]
    profile = choose_profile(runs, [p for _, _, p in loaded], attacks, cross_profile)
    restorers = [(name, model) for name, model, _ in loaded]
    names = [name for name, _ in restorers]
    # two runs of one configuration (e.g. 10 and 30 epochs) are told apart by their folder
    restorers = [
        (f"{name} [{Path(run).name}]" if names.count(name) > 1 else name, model)
        for run, (name, model) in zip(runs, restorers)
    ]
    # filter parameters from the val town, at a middle level
    val = RestorationFrames(
        data,
        "val",
        temporal=True,
        level=2,
        seed=seeds.offset(seed, seeds.VAL_ATTACKS),
        limit=6,
        attacks=profile,
    )
    val_samples = [
        (_image(s["degraded"]), _image(s["clean"]), _image(s["previous"]))
        for s in (val[i] for i in range(min(6, len(val))))
    ]
    chosen = {name: get_filter(name, **choose_parameters(name, val_samples)) for name in wanted}
    methods = ["unguarded", *chosen, *(name for name, _ in restorers)]
    gate = load_detector(detector, dev) if detector else None
    if gate is not None:
        methods += [f"{name}{GATED}" for name, _ in restorers]
    if clean_chroma:
        methods += [f"{name}{CLEAN_CHROMA}" for name, _ in restorers]
    # the grid shows the attacked frame, the first filter (median by default) and up to two restorers
    shown = ["unguarded", wanted[0], *[name for name, _ in restorers][-2:]]
    results: dict[str, dict[int, dict[str, float]]] = {m: {} for m in methods}
    grid_rows = []
    bar = tqdm(total=len(LEVELS) * frames, desc="eval", unit="frame", disable=None if progress else True)
    for level in LEVELS:
        bar.set_postfix(level=level)
        test = evaluation_frames(data, level, seed=seed, frames=frames, attacks=profile)
        sums = {m: dict.fromkeys(IMAGE_METRICS, 0.0) for m in methods}
        # an unchanged frame's PSNR is infinite: the mean counts it as 100 dB, and the table gives
        # the mean over the other frames with the number of unchanged ones
        unchanged = dict.fromkeys(methods, 0)
        confusion = {m: Confusion() for m in methods}
        n = min(frames, len(test))
        for index in range(n):
            s = test[index]
            episode, i = test.items[index]
            truth = test.dataset.load_frame(episode, i, ("labels",))["labels"]
            clean, degraded, previous = _image(s["clean"]), _image(s["degraded"]), _image(s["previous"])
            outputs = {"unguarded": degraded}
            for name, f in chosen.items():
                outputs[name] = f(degraded, previous)
            outputs.update(_restore(restorers, s["degraded"], s["previous"], dev))
            if gate is not None:
                flagged = detect_predict(gate, s["degraded"][None].to(dev))[0][0] > gate.threshold
                for name, _ in restorers:
                    outputs[f"{name}{GATED}"] = outputs[name] if flagged else degraded
            if clean_chroma:
                for name, _ in restorers:
                    outputs[f"{name}{CLEAN_CHROMA}"] = with_chroma(outputs[name], clean)
            for name, img in outputs.items():
                m = image_metrics(img.astype(np.float32), clean)
                for k in IMAGE_METRICS:
                    sums[name][k] += m[k] if np.isfinite(m[k]) else 100.0
                unchanged[name] += not np.isfinite(m["psnr"])
                confusion[name].add(truth, predict(segnet, img, dev))
            if index == 0:
                grid_rows.append(_grid_row(f"level {level}", clean, outputs, segnet, dev, shown))
            bar.update(1)
        for name in methods:
            results[name][level] = {k: v / n for k, v in sums[name].items()}
            u = unchanged[name]
            results[name][level]["frames"] = n
            results[name][level]["unchanged_frames"] = u
            results[name][level]["psnr_changed"] = (
                (sums[name]["psnr"] - 100.0 * u) / (n - u) if n > u else None
            )
            results[name][level]["pixel_accuracy"] = confusion[name].pixel_accuracy()
            results[name][level]["miou"] = confusion[name].mean_iou()
            results[name][level]["class_iou"] = {CLASSES[c].name: v for c, v in confusion[name].iou().items()}
    bar.close()
    grid_rows.append(_blank_row(data, chosen, restorers, segnet, dev, shown, seed, profile))
    summary = {
        m: {k: float(np.mean([results[m][lv][k] for lv in LEVELS[1:]])) for k in REPORTED} for m in methods
    }
    clean_miou = results["unguarded"][0]["miou"]
    for m in methods:
        summary[m]["miou_drop_from_clean"] = relative_drop(summary[m]["miou"], clean_miou)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {
        "methods": methods,
        "per_level": results,
        "mean_levels_1_4": summary,
        "frames_per_level": frames,
        "attacks": profile,
        "attack_profile": asdict(get_profile(profile)),
        "filters": {name: f.__dict__ for name, f in chosen.items()},
        "clean_miou": clean_miou,
        "paper_table2": {m: dict(zip(METRICS, v)) for m, v in PAPER_TABLE2.items()},
    }
    if gate is not None:
        report["detection"] = detection_report(gate, data, profile, frames=frames, seed=seed, device=dev)
        report["detector"] = str(detector)
    (out_dir / "results.json").write_text(
        json.dumps(report, indent=2, default=float) + "\n", encoding="utf-8"
    )
    _write_csv(out_dir / "results.csv", results)
    (out_dir / "table.md").write_text(_table(report), encoding="utf-8")
    (out_dir / "findings.md").write_text(findings(report), encoding="utf-8")
    header = _header(["clean", "attacked", *shown[1:]])
    cv2.imwrite(str(out_dir / "grid.png"), np.vstack([header, *grid_rows])[:, :, ::-1])
    plots.plot_levels(results, LEVELS, out_dir / "levels.png")
    return report


def _restore(restorers, degraded: torch.Tensor, previous: torch.Tensor, dev) -> dict[str, np.ndarray]:
    """Each restorer's output, (H, W, 3) float32 in [0, 1]; STAE also gets the previous frame."""
    out = {}
    with torch.no_grad():
        for name, model in restorers:
            x = degraded[None].to(dev)
            p = previous[None].to(dev) if model.temporal else None
            out[name] = model(x, p)[0].clamp(0, 1).cpu().numpy().transpose(1, 2, 0)
    return out


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    out = np.ascontiguousarray(tile)
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _header(names: list[str]) -> np.ndarray:
    """A white strip with each column's name; a name too long for its column is drawn smaller."""
    strip = np.full((20, TILE[0] * len(names), 3), 255, np.uint8)
    font, room = cv2.FONT_HERSHEY_SIMPLEX, TILE[0] - 8
    for i, name in enumerate(names):
        scale = 0.45
        while scale > 0.2 and cv2.getTextSize(name, font, scale, 1)[0][0] > room:
            scale *= 0.95
        cv2.putText(strip, name, (i * TILE[0] + 4, 14), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def _grid_row(
    title: str, clean: np.ndarray, outputs: dict[str, np.ndarray], segnet, dev, names: list[str]
) -> np.ndarray:
    """clean | attacked | filtered | restored..., each above its segmentation, at tile size."""
    tiles = []
    for k, img in enumerate([clean, *(outputs[n] for n in names)]):
        u8 = (np.clip(img, 0, 1) * 255).astype(np.uint8)
        seg = colorize(predict(segnet, u8, dev))
        pair = [cv2.resize(a, TILE, interpolation=cv2.INTER_AREA) for a in (u8, seg)]
        if k == 0:
            pair[0] = _label(pair[0], title)
        tiles.append(np.vstack(pair))
    return np.hstack(tiles)


def _blank_row(
    data: str, filters, restorers, segnet, dev, names: list[str], seed: int, profile: str
) -> np.ndarray:
    """A frame whose blanked regions only the temporal model can fill from the previous frame."""
    test = RestorationFrames(data, "test", temporal=True, level=0, seed=seed, limit=1)
    s = test[0]
    clean, previous_clean = _image(s["clean"]), _image(s["previous"])
    rng = np.random.default_rng(seeds.offset(seed, seeds.TEMPORAL_DEMO))
    # blanks only, placed apart in the two frames, with the profile's light noise
    attack = Attack(
        level=3, noises=("gaussian",), artifact="blank", profile=get_profile(profile), strength=(0.5,)
    )
    previous = attack.apply(previous_clean, rng)
    degraded = attack.apply(clean, rng)
    outputs = {"unguarded": degraded}
    outputs.update({name: f(degraded, previous) for name, f in filters.items()})
    outputs.update(
        _restore(
            restorers,
            torch.from_numpy(degraded.transpose(2, 0, 1).copy()),
            torch.from_numpy(previous.transpose(2, 0, 1).copy()),
            dev,
        )
    )
    return _grid_row("blank regions", clean, outputs, segnet, dev, names)


def _write_csv(path: Path, results: dict[str, dict[int, dict[str, float]]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["method", "level", *REPORTED])
        for method, levels in results.items():
            for level, m in levels.items():
                w.writerow([method, level, *(f"{m[k]:.6f}" for k in REPORTED)])


def label(method: str, report: dict[str, Any]) -> str:
    """A method as the tables name it: a filter with its parameters, e.g. `median (ksize=5)`."""
    params = report.get("filters", {}).get(method)
    if not params:
        return method
    values = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
    return f"{method} ({values})"


def _psnr(r: dict[str, Any]) -> str:
    """A level's PSNR: ∞ when every frame is unchanged; with some unchanged, the mean over the others."""
    unchanged = r.get("unchanged_frames", 0)
    if r["mse"] == 0 or (unchanged and r.get("psnr_changed") is None):
        return "∞"
    if unchanged:
        return f"{r['psnr_changed']:.2f} ({unchanged} of {r['frames']} frames unchanged: ∞)"
    return f"{r['psnr']:.2f}"


def _table(report: dict[str, Any]) -> str:
    oracle_note = [
        "",
        f"A row ending `{CLEAN_CHROMA}` is the restorer's output with its chroma (Cr, Cb of YCrCb) "
        "replaced by the clean frame's: what segmentation would read had it lost no colour, an "
        "upper bound, not a method.",
    ]
    lines = [
        "# Results on the test town",
        "",
        f"Attack profile `{report['attacks']}`. Mean over attack levels 1-4, {report['frames_per_level']} "
        f"frames per level; segmentation by the model trained on clean frames "
        f"(clean mIoU {report['clean_miou']:.4f}).",
        "",
        "The paper's own Table 2 figures (its CS & CL data, its models) stand beside ours for reference. "
        "Filters are named with the parameters chosen on the val town. PSNR ∞: the frame is unchanged "
        "(the unguarded clean frame, or a gated row's unflagged frame). Where some frames of a level are "
        "unchanged, its PSNR is the mean over the others; the means over levels 1-4 and results.json's "
        "`psnr` count an unchanged frame as 100 dB (`psnr_changed` and `unchanged_frames` beside it). "
        "Colour kept, in the tables per level: the least-squares slope of a frame's chroma (8x8 block "
        "means less their grey) on the clean frame's; 1 keeps its colour, 0.8 greys it by a fifth.",
        *(oracle_note if any(m.endswith(CLEAN_CHROMA) for m in report["methods"]) else []),
        "",
        "| method | MSE | PSNR | SSIM | pixel accuracy | mIoU | mIoU drop from clean "
        "| paper MSE | paper PSNR | paper SSIM | paper pixel accuracy | paper IoU |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in report["methods"]:
        s = report["mean_levels_1_4"][m]
        paper = PAPER_TABLE2.get(m)
        theirs = (
            f"{paper[0]:.4f} | {paper[1]:.2f} | {paper[2]:.4f} | {paper[3]:.4f} | {paper[4]:.4f}"
            if paper
            else "– | – | – | – | –"
        )
        lines.append(
            f"| {label(m, report)} | {s['mse']:.4f} | {s['psnr']:.2f} | {s['ssim']:.4f} | "
            f"{s['pixel_accuracy']:.4f} | {s['miou']:.4f} | {100 * s['miou_drop_from_clean']:.1f}% | "
            f"{theirs} |"
        )
    for level in LEVELS:
        lines += [
            "",
            f"## Level {level}",
            "",
            "| method | MSE | PSNR | SSIM | colour kept | pixel accuracy | mIoU |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in report["methods"]:
            r = report["per_level"][m][level]
            lines.append(
                f"| {label(m, report)} | {r['mse']:.4f} | {_psnr(r)} | {r['ssim']:.4f} | {r['colour']:.2f} | "
                f"{r['pixel_accuracy']:.4f} | {r['miou']:.4f} |"
            )
    lines += ["", *_class_iou_table(report)]
    if "detection" in report:
        lines += ["", format_detection(report["detection"])]
    return "\n".join(lines) + "\n"


ROAD_USERS = ("Vehicles", "Pedestrian")


def _class_iou_table(report: dict[str, Any]) -> list[str]:
    """IoU of the road users per level: what a driving system most needs to see."""
    lines = [
        f"## IoU of {' and '.join(ROAD_USERS)}",
        "",
        f"Per level, {' / '.join(ROAD_USERS)} (– where the test frames hold no pixel of the class).",
        "",
        "| method | " + " | ".join(f"level {lv}" for lv in LEVELS) + " |",
        "|---|" + "---|" * len(LEVELS),
    ]
    for m in report["methods"]:
        cells = []
        for lv in LEVELS:
            iou = report["per_level"][m][lv].get("class_iou", {})
            cells.append(" / ".join(f"{iou[c]:.3f}" if c in iou else "–" for c in ROAD_USERS))
        lines.append(f"| {label(m, report)} | " + " | ".join(cells) + " |")
    return lines


# lower is better for MSE only
HIGHER_IS_BETTER = {"mse": False, "psnr": True, "ssim": True, "pixel_accuracy": True, "miou": True}


def _better(a: float, b: float, metric: str) -> bool:
    return a < b if not HIGHER_IS_BETTER[metric] else a > b


def findings(report: dict[str, Any]) -> str:
    """The paper's four findings, each checked against this evaluation's numbers."""
    mean = report["mean_levels_1_4"]
    per_level = report["per_level"]
    lines = ["# The paper's findings on this data", ""]

    def missing(*names: str) -> list[str]:
        return [n for n in names if n not in mean]

    def verdict(ok: bool) -> str:
        return "**holds**" if ok else "**does not hold**"

    # 1. skip connections beat the plain autoencoder
    if not missing("AE(MSE)", "SCAE(MSE)"):
        wins = [k for k in METRICS if _better(mean["SCAE(MSE)"][k], mean["AE(MSE)"][k], k)]
        lines.append(
            f"1. Skip connections beat the plain AE (SCAE(MSE) vs AE(MSE), mean of levels 1-4): "
            f"{verdict(len(wins) == len(METRICS))}; SCAE is better on {len(wins)} of {len(METRICS)} "
            f"metrics ({', '.join(wins) or 'none'}); PSNR {mean['SCAE(MSE)']['psnr']:.2f} vs "
            f"{mean['AE(MSE)']['psnr']:.2f} dB, mIoU {mean['SCAE(MSE)']['miou']:.4f} vs "
            f"{mean['AE(MSE)']['miou']:.4f}."
        )
    else:
        lines.append(
            f"1. Skip connections vs plain AE: not measured ({', '.join(missing('AE(MSE)', 'SCAE(MSE)'))} "
            "not evaluated)."
        )
    # 2. SSIM-MSE beats either loss alone under strong attack (levels 3-4), on segmentation
    names = ("SCAE(SSIM-MSE)", "SCAE(MSE)", "SCAE(SSIM)")
    if not missing(*names):
        strong = {
            n: {k: float(np.mean([per_level[n][lv][k] for lv in (3, 4)])) for k in ("pixel_accuracy", "miou")}
            for n in names
        }
        ok = all(_better(strong[names[0]][k], strong[n][k], k) for n in names[1:] for k in strong[names[0]])
        lines.append(
            "2. SSIM-MSE beats MSE and SSIM alone under strong attack (levels 3-4, segmentation): "
            f"{verdict(ok)}; "
            + "; ".join(
                f"{n} pixel accuracy {strong[n]['pixel_accuracy']:.4f}, mIoU {strong[n]['miou']:.4f}"
                for n in names
            )
            + "."
        )
    else:
        lines.append(f"2. Loss functions: not measured ({', '.join(missing(*names))} not evaluated).")
    # 3. STAE is best on every metric: the paper's STAE(SSIM-MSE), else one trained with terms
    # added to that loss (make train's, "STAE(SSIM-MSE + 8 chroma-MSE + 1 relative-chroma-MSE)")
    candidates = [m for m in mean if m.startswith("STAE(SSIM-MSE") and not m.endswith(VARIANTS)]
    stae = min(candidates, key=len, default=None)  # the plain one has the shortest name
    if stae is not None:
        # a gated or clean-chroma row is STAE itself under other conditions, not a rival method
        others = [m for m in report["methods"] if m != stae and not m.endswith(VARIANTS)]
        lost = {k: [m for m in others if not _better(mean[stae][k], mean[m][k], k)] for k in METRICS}
        ok = not any(lost.values())
        detail = "; ".join(f"{k}: behind {', '.join(v)}" for k, v in lost.items() if v) or "best on all"
        lines.append(f"3. {stae} is best on every metric (mean of levels 1-4): {verdict(ok)}; {detail}.")
        clean = per_level["unguarded"][0]
        pa = (
            mean[stae]["pixel_accuracy"] / clean["pixel_accuracy"]
            if clean["pixel_accuracy"]
            else float("nan")
        )
        iou = mean[stae]["miou"] / clean["miou"] if clean["miou"] else float("nan")
        lines.append(
            f"4. Segmentation on restored frames comes close to clean (the paper: within 5-6%): "
            f"{stae} reaches {100 * pa:.1f}% of clean pixel accuracy "
            f"({mean[stae]['pixel_accuracy']:.4f} of {clean['pixel_accuracy']:.4f}) and {100 * iou:.1f}% of "
            f"clean mIoU ({mean[stae]['miou']:.4f} of {clean['miou']:.4f}); "
            f"goal >= 95% of clean pixel accuracy: {verdict(pa >= 0.95)}."
        )
    else:
        lines.append("3-4. STAE: not measured (STAE(SSIM-MSE) not evaluated).")
    return "\n".join(lines) + "\n"
