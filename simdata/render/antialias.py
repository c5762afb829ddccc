"""Anti-aliasing of the colour pass after it is drawn: FXAA, on the CPU.

Multisampling doubles the colour pass on a software rasteriser (see the README's speed
table), so by default the colour image is smoothed afterwards instead, with the method of
Lottes' FXAA 3.11 (quality variant): find pixels on a luma edge, decide whether the edge
runs horizontally or vertically, walk along it to both ends, and blend each pixel with
its neighbour across the edge by how far it sits from the edge's centre (plus a sub-pixel
term for single-pixel features). Labels, depth and instances are never touched: they come
from their own pass and stay exact.

Everything is vectorised over the edge pixels only, so the cost follows the edges.
"""

from __future__ import annotations

import cv2
import numpy as np

# how a colour pass can be anti-aliased (simdata.render.renderer): FXAA here, 4x multisampling, or not
ANTIALIAS_MODES = ("fxaa", "msaa", "none")

# FXAA 3.11's quality settings (its defaults: edge threshold 1/6, minimum 1/12 ... 1/32)
EDGE_THRESHOLD_SHIFT = 3  # an edge's local contrast is at least 1/8 (>> 3) of its brightest luma
EDGE_THRESHOLD_MIN = 16  # ... and at least 16 of 255 (1/16: dark areas keep their noise)
SUBPIX = 0.75  # how strongly one-pixel features are softened (0 off, 1 softest)
# distances [px] along the edge at which its ends are looked for
SEARCH_STEPS = (1, 2, 4, 8, 12)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
_SQUARE = np.ones((3, 3), np.uint8)
CREASE = 0.05  # a change of slope of 1/depth, relative to 1/depth, that is a crease or a silhouette


def geometry_edges(labels: np.ndarray, instances: np.ndarray | None, depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels within one pixel of a silhouette or a crease, where aliasing shows.

    From the exact passes: a change of class or of instance id, or a kink in inverse depth
    (linear across the screen on any plane, so it bends only where surfaces meet or end).
    """
    edges = cv2.dilate(labels, _SQUARE) != cv2.erode(labels, _SQUARE)
    if instances is not None:
        edges |= cv2.dilate(instances, _SQUARE) != cv2.erode(instances, _SQUARE)
    inverse = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), 0.0).astype(np.float32)
    kink = np.abs(cv2.Laplacian(inverse, cv2.CV_32F, ksize=1)) > CREASE * inverse
    return edges | (cv2.dilate(kink.view(np.uint8), _SQUARE) > 0)


def fxaa(rgb: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
    """The image (H, W, 3) uint8 with its edges anti-aliased; a new array, same shape.

    `where` (H, W) bool limits it to those pixels (e.g. `geometry_edges`), so textures keep
    their detail and the cost follows the silhouettes.
    """
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"fxaa needs an (H, W, 3) uint8 image, got {rgb.dtype} {rgb.shape}")
    h, w = rgb.shape[:2]
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)  # Rec. 601 luma
    hi, lo = cv2.dilate(gray, _CROSS), cv2.erode(gray, _CROSS)
    contrast = cv2.subtract(hi, lo)
    edge = (contrast >= EDGE_THRESHOLD_MIN) & (contrast >= (hi >> EDGE_THRESHOLD_SHIFT))
    if where is not None:
        edge &= where
    ys, xs = np.nonzero(edge)
    out = rgb.copy()
    if not len(ys):
        return out
    # luma padded by the search's reach, flattened: no index ever needs clipping
    pad = SEARCH_STEPS[-1] + 1
    stride = w + 2 * pad
    lum = np.pad(gray.astype(np.float32) / 255.0, pad, mode="edge").ravel()
    base = (ys + pad) * stride + (xs + pad)

    def at(dy: int, dx: int) -> np.ndarray:
        return lum[base + dy * stride + dx]

    lm, ln, ls, lw, le = at(0, 0), at(-1, 0), at(1, 0), at(0, -1), at(0, 1)
    lnw, lne, lsw, lse = at(-1, -1), at(-1, 1), at(1, -1), at(1, 1)
    rng = contrast[ys, xs].astype(np.float32) / 255.0
    # sub-pixel term: how far the centre stands out from its 3x3 low-pass
    low_pass = (2.0 * (ln + ls + lw + le) + (lnw + lne + lsw + lse)) / 12.0
    a = np.minimum(np.abs(low_pass - lm) / rng, 1.0)
    subpix = ((-2.0 * a + 3.0) * a * a) ** 2 * SUBPIX
    # a horizontal edge changes from row to row: second differences down the three columns
    horizontal = (
        np.abs(lnw - 2.0 * lw + lsw) + 2.0 * np.abs(ln - 2.0 * lm + ls) + np.abs(lne - 2.0 * le + lse)
    ) >= (np.abs(lnw - 2.0 * ln + lne) + 2.0 * np.abs(lw - 2.0 * lm + le) + np.abs(lsw - 2.0 * ls + lse))
    # the neighbour across the edge: the side with the steeper step
    before = np.where(horizontal, ln, lw)  # above / left
    after = np.where(horizontal, ls, le)  # below / right
    toward_before = np.abs(before - lm) >= np.abs(after - lm)
    across_luma = np.where(toward_before, before, after)
    gradient = np.maximum(np.abs(before - lm), np.abs(after - lm)) * 0.25
    edge_luma = (across_luma + lm) * 0.5  # halfway between the pixel and across the edge
    # flat-index steps along the edge and across it
    along = np.where(horizontal, 1, stride)
    across = np.where(horizontal, stride, 1) * np.where(toward_before, -1, 1)
    # walk along the edge both ways until the luma pair no longer matches the edge's
    ends, distances = [], []
    for direction in (-1, 1):
        end = np.zeros_like(lm)
        dist = np.full(lm.shape, float(SEARCH_STEPS[-1]), np.float32)
        open_ = np.arange(len(lm))
        for step in SEARCH_STEPS:
            q = base[open_] + (direction * step) * along[open_]
            value = (lum[q] + lum[q + across[open_]]) * 0.5 - edge_luma[open_]
            end[open_] = value
            found = np.abs(value) >= gradient[open_]
            dist[open_[found]] = step
            open_ = open_[~found]
            if not len(open_):
                break
        ends.append(end)
        distances.append(dist)
    (end_neg, end_pos), (dist_neg, dist_pos) = ends, distances
    nearer_neg = dist_neg < dist_pos
    dist = np.minimum(dist_neg, dist_pos)
    # blend only towards the end whose luma moves away from the pixel's side of the edge
    centre_below = (lm - edge_luma) < 0
    good = np.where(nearer_neg, (end_neg < 0) != centre_below, (end_pos < 0) != centre_below)
    edge_offset = np.where(good, 0.5 - dist / (dist_neg + dist_pos), 0.0)
    offset = np.maximum(edge_offset, subpix)[:, None]
    # the neighbour across the edge, in the unpadded image
    flat = rgb.reshape(-1, 3)
    here = ys * w + xs
    step_y, step_x = np.divmod(across + pad * (stride + 1), stride)
    there = np.clip(ys + step_y - pad, 0, h - 1) * w + np.clip(xs + step_x - pad, 0, w - 1)
    mixed = flat[here].astype(np.float32) * (1.0 - offset) + flat[there].astype(np.float32) * offset
    out.reshape(-1, 3)[here] = np.rint(mixed).astype(np.uint8)
    return out
