"""The materials of a town's world: one texture atlas built from procedural textures, and surface properties.

Every material owns a run of cells in a single ATLAS_GRID x ATLAS_GRID atlas (see
simdata.world.geometry), so the whole static world of a tile is one draw call. Each material
also says how rough it is, how much wetness darkens it, and which cells glow at night
(windows, lamps). No OpenGL here; the renderer uploads the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from simdata import seeds
from simdata.town.recipe import Recipe
from simdata.world import textures
from simdata.world.geometry import ATLAS_GRID
from simdata.world.ground import MATERIAL_CLASS
from simdata.world.roadside import FACADE_CELLS, SIGN_SPEEDS_KMH

CELL_PX = 128

# Cells of the "actor" material: vehicles, people and traffic-light lamps.
ACTOR_CELLS = (
    "paint",
    "glass",
    "tyre",
    "headlight",
    "taillight",
    "trousers0",
    "trousers1",
    "trousers2",
    "skin0",
    "skin1",
    "skin2",
    "skin3",
    "lamp_r",
    "lamp_y",
    "lamp_g",
)
N_TROUSERS, N_SKINS = 3, 4


@dataclass(frozen=True, eq=False)
class MaterialSpec:
    """A material: its atlas cells and surface properties."""

    # semantic class its geometry is labelled with ("" for actors, labelled per node)
    class_name: str
    cells: tuple[np.ndarray, ...]
    # emissive cells (same count as cells) or None
    glow: tuple[np.ndarray, ...] | None = None
    roughness: float = 0.8
    # fraction by which full wetness darkens it (wet surfaces also turn glossy)
    wet_darkening: float = 0.0


@dataclass(frozen=True, eq=False)
class Atlas:
    """All cells of all materials, laid out in one image, plus each material's first cell."""

    image: np.ndarray
    glow: np.ndarray
    offsets: dict[str, int]
    specs: dict[str, MaterialSpec]

    def cell(self, material: str, local: int = 0) -> int:
        return self.offsets[material] + local


def solid(rgb: tuple[int, int, int], px: int = CELL_PX) -> np.ndarray:
    return np.full((px, px, 3), rgb, np.uint8)


def _slats(size: int, seed: int) -> np.ndarray:
    """A garden fence of vertical boards with gaps."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size, 3), (70, 80, 60), np.uint8)
    board = size // 8
    for i in range(8):
        tone = rng.uniform(0.8, 1.1)
        img[:, i * board : (i + 1) * board - 3] = np.clip(np.array([125, 88, 58]) * tone, 0, 255)
    for row in (size // 5, 3 * size // 4):
        img[row : row + 5] = (92, 64, 42)
    return img


def _beam(size: int) -> np.ndarray:
    """Galvanised steel with the two grooves of a W-beam guard rail."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = (168, 172, 174)
    v = np.arange(size)
    for centre in (size // 3, 2 * size // 3):
        img[np.abs(v - centre) < size // 16] = (128, 132, 136)
    img[: size // 20] = img[-size // 20 :] = (190, 194, 196)
    return img


def _sign_face(kind: str, size: int = CELL_PX) -> np.ndarray:
    """A traffic-sign face on grey metal: stop, yield, back, or a speed limit in km/h."""
    img = np.full((size, size, 3), (150, 150, 150), np.uint8)
    c, r = size // 2, int(size * 0.47)
    thick = max(2, size // 40)
    if kind == "stop":
        angles = np.radians(22.5 + 45 * np.arange(8))
        pts = np.column_stack([c + r * np.cos(angles), c + r * np.sin(angles)]).astype(np.int32)
        cv2.fillPoly(img, [pts], (200, 20, 25))
        cv2.polylines(img, [pts], True, (245, 245, 245), thick)
        cv2.putText(
            img,
            "STOP",
            (int(size * 0.14), int(size * 0.6)),
            cv2.FONT_HERSHEY_SIMPLEX,
            size / 150,
            (250, 250, 250),
            thick,
            cv2.LINE_AA,
        )
    elif kind == "yield":
        pts = np.array(
            [[c - r, int(size * 0.12)], [c + r, int(size * 0.12)], [c, int(size * 0.92)]], np.int32
        )
        cv2.fillPoly(img, [pts], (200, 20, 25))
        inner = ((pts - [c, size // 2]) * 0.7 + [c, size // 2]).astype(np.int32)
        cv2.fillPoly(img, [inner], (245, 245, 245))
    elif kind.isdigit():
        cv2.circle(img, (c, c), r, (200, 20, 25), -1, cv2.LINE_AA)
        cv2.circle(img, (c, c), int(r * 0.78), (245, 245, 245), -1, cv2.LINE_AA)
        cv2.putText(
            img,
            kind,
            (int(size * 0.24), int(size * 0.64)),
            cv2.FONT_HERSHEY_SIMPLEX,
            size / 100,
            (15, 15, 15),
            thick + 1,
            cv2.LINE_AA,
        )
    return img


def build_materials(recipe: Recipe, seed: int = 0) -> dict[str, MaterialSpec]:
    """Every material of a town's world and its actors, textures drawn for this town."""
    rng = np.random.default_rng(seeds.town_stream(seed, seeds.MATERIALS))
    px = CELL_PX
    kinds = recipe.roadside.facade_kinds
    facades, windows = [], []
    for i in range(FACADE_CELLS):
        style = textures.facade_style(rng, kinds[i % len(kinds)])
        img, mask = textures.facade(
            style, floors=4, bays=4, px_per_bay=px // 4, px_per_floor=px // 4, seed=seed + 31 * i
        )
        facades.append(img)
        glow = np.zeros((*mask.shape, 3), np.uint8)
        glow[mask > 0] = (255, 214, 160)
        windows.append(glow)
    roofs = [
        textures.concrete(px, seed=seed + 1, rgb=(120, 118, 115)),
        textures.concrete(px, seed=seed + 2, rgb=(95, 90, 88)),
    ]
    dark = np.zeros((px, px, 3), np.uint8)
    actor_cells = [
        solid((235, 235, 235)),
        solid((18, 22, 28)),
        solid((12, 12, 12)),
        solid((200, 200, 190)),
        solid((110, 10, 10)),
        solid((35, 45, 75)),
        solid((25, 25, 25)),
        solid((120, 105, 80)),
        solid((237, 194, 158)),
        solid((194, 145, 107)),
        solid((140, 97, 66)),
        solid((89, 61, 43)),
        solid((255, 30, 20)),
        solid((255, 170, 20)),
        solid((40, 255, 120)),
    ]
    # head and tail lamps glow only when a vehicle's pose switches them on (simdata.render.renderer)
    actor_glow = (
        [dark] * 3
        + [solid((255, 250, 235)), solid((255, 30, 20))]
        + [dark] * 7
        + [solid((255, 30, 20)), solid((255, 170, 20)), solid((40, 255, 120))]
    )
    specs = {
        "road": MaterialSpec(
            "Road",
            tuple(textures.asphalt(px, seed=seed + i, wear=0.15 + 0.15 * i) for i in range(4)),
            roughness=0.9,
            wet_darkening=0.45,
        ),
        "marking": MaterialSpec("RoadLine", (solid((215, 215, 205)),), roughness=0.6, wet_darkening=0.15),
        "sidewalk": MaterialSpec(
            "Sidewalk",
            (textures.paving(px, seed=seed, tile_px=32), textures.concrete(px, seed=seed)),
            roughness=0.85,
            wet_darkening=0.35,
        ),
        "terrain": MaterialSpec(
            "Terrain",
            (textures.grass(px, seed=seed), textures.soil(px, seed=seed)),
            roughness=0.95,
            wet_darkening=0.25,
        ),
        "building": MaterialSpec(
            "Building",
            tuple(facades + roofs),
            tuple(windows + [dark, dark]),
            roughness=0.7,
            wet_darkening=0.2,
        ),
        "wall": MaterialSpec(
            "Wall",
            (
                textures.brick(px, seed=seed),
                textures.concrete(px, seed=seed + 3),
                textures.concrete(px, seed=seed + 4, rgb=(205, 190, 160)),
            ),
            roughness=0.85,
            wet_darkening=0.25,
        ),
        "fence": MaterialSpec("Fence", (_slats(px, seed),), roughness=0.8, wet_darkening=0.2),
        "guardrail": MaterialSpec("GuardRail", (_beam(px),), roughness=0.35, wet_darkening=0.1),
        "vegetation": MaterialSpec(
            "Vegetation",
            (
                textures.leaves(px, seed=seed),
                textures.leaves(px, seed=seed + 1, rgb=(85, 115, 45)),
                textures.leaves(px, seed=seed + 2, rgb=(60, 90, 45)),
                textures.bark(px, seed=seed),
                textures.leaves(px, seed=seed + 3, rgb=(45, 80, 35)),
            ),
            roughness=0.9,
            wet_darkening=0.15,
        ),
        "pole": MaterialSpec("Pole", (solid((120, 122, 126)),), roughness=0.45, wet_darkening=0.1),
        "lamp": MaterialSpec("Pole", (solid((200, 200, 190)),), (solid((255, 225, 170)),), roughness=0.3),
        "sign": MaterialSpec(
            "TrafficSign",
            tuple(
                [_sign_face("stop"), _sign_face("yield"), _sign_face("back")]
                + [_sign_face(str(v)) for v in SIGN_SPEEDS_KMH]
            ),
            roughness=0.5,
            wet_darkening=0.05,
        ),
        "signal": MaterialSpec("TrafficLight", (solid((14, 14, 14)),), roughness=0.5),
        "actor": MaterialSpec("", tuple(actor_cells), tuple(actor_glow), roughness=0.35),
    }
    assert set(specs) - {"actor"} == set(MATERIAL_CLASS), "every world material needs a spec"
    return specs


def build_atlas(specs: dict[str, MaterialSpec], cell_px: int = CELL_PX) -> Atlas:
    """Lay every material's cells out in one atlas (row-major), with a matching glow atlas."""
    total = sum(len(s.cells) for s in specs.values())
    if total > ATLAS_GRID**2:
        raise ValueError(f"materials need {total} atlas cells; the atlas has {ATLAS_GRID**2}")
    size = ATLAS_GRID * cell_px
    image = np.zeros((size, size, 3), np.uint8)
    glow = np.zeros((size, size, 3), np.uint8)
    offsets, index = {}, 0
    for name, spec in specs.items():
        offsets[name] = index
        for k, cell in enumerate(spec.cells):
            # pyrender uploads image row 0 at v = 1, so cell rows count up from the bottom
            row, c = divmod(index, ATLAS_GRID)
            r = ATLAS_GRID - 1 - row
            window = (slice(r * cell_px, (r + 1) * cell_px), slice(c * cell_px, (c + 1) * cell_px))
            if cell.shape[:2] != (cell_px, cell_px):
                cell = cv2.resize(cell, (cell_px, cell_px), interpolation=cv2.INTER_AREA)
            image[window] = cell
            if spec.glow is not None:
                glow[window] = spec.glow[k]
            index += 1
    return Atlas(image=image, glow=glow, offsets=offsets, specs=specs)
