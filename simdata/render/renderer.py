"""Renders the ego camera offscreen with pyrender: RGB, exact labels, instance ids and depth.

pyrender is loaded, on its platform and patched for this stack, by simdata.render.compat,
which holds every use of pyrender's internals. Draw calls, not triangles, dominate the cost
on a software rasteriser, so:
- the static world is one node per tile (every material in one atlas, the class id and
  surface properties per vertex), culled by distance and view direction;
- moving actors are instanced: one draw per (shape, paint) group, posed from the traffic
  snapshot each frame, and so are the lit lamps of traffic-light heads;
- pyrender runs our own shaders (simdata/render/shaders): a light forward shader and a label
  pass that reads class ids per vertex, so every label pixel is an exact table id.
Sky is wherever nothing was drawn, which is where depth is 0.

Each frame draws two passes. The label pass, never multisampled, writes the class id and
the instance id of every pixel, and the depth. The colour pass draws the same geometry;
it is anti-aliased afterwards with FXAA along the label pass's silhouettes and creases
(`antialias="fxaa"`, the default; simdata.render.antialias), or drawn with 4x multisampling
(`"msaa"`: twice the cost on a software rasteriser, nearly free on a GPU), or left as it
is (`"none"`). An actor's instance id and which of its lamps are lit ride in the bottom
row of its instanced pose, so the same vertices are drawn in both passes whatever the
weather: weather changes the colour pass only.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from importlib import resources

import numpy as np

from simdata import classes
from simdata.camera import Camera
from simdata.render import compat
from simdata.render.antialias import ANTIALIAS_MODES, fxaa, geometry_edges
from simdata.render.compat import RenderError
from simdata.render.weather import Lighting, compose
from simdata.snapshot import Snapshot
from simdata.world import actors
from simdata.world.geometry import MeshData, add_box, cell_origins
from simdata.world.ground import MATERIAL_CLASS, TILE_M, World
from simdata.world.materials import ACTOR_CELLS, N_SKINS, N_TROUSERS, Atlas

SHADOW_HALF_M = 80.0  # the sun's shadow map covers this far around the view
SHADOW_TEX_PX = 1024
SHADOW_SNAP_M = 8.0  # the shadow map's focus moves in steps of this
LOD_M = 90.0  # beyond this, tiles are drawn without THIN_MATERIALS
THIN_MATERIALS = frozenset({"pole", "lamp", "sign", "signal", "marking", "fence"})
POINT_LIGHTS = 6  # street lamps lit near the camera at night
# our shader divides a light's intensity by 1 + distance^2 [m]
LAMP_INTENSITY = 18.0
HEADLIGHT_INTENSITY = 45.0
# Actors are drawn, and so annotated, this far from the camera (one setting for both)
VEHICLE_RANGE_M = 150.0
PERSON_RANGE_M = 80.0
HEAD_RANGE_M = 90.0
MSAA_SAMPLES = 4
PERSON_LOOKS = 4  # trousers and skin combinations; shirts take their colour per person


def paint_code(srgb) -> float:
    """An sRGB colour (0..1) as the pose element the colour shader reads: 1 + 0xRRGGBB,
    exact in a float32."""
    r, g, b = (int(round(float(c) * 255.0)) for c in srgb)
    return float(1 + (r << 16) + (g << 8) + b)


# the last vertex-surface channel of actor parts (read by simdata/render/shaders/mesh.vert)
PART_CODES = {"paint": 1.0, "headlight": 2.0, "taillight": 3.0}
MAX_INSTANCES = 65535  # instance ids are uint16; 0 is "no actor"


@dataclass(frozen=True)
class Placed:
    """An actor drawn in a frame: its instance id, its traffic id, class and type (a SUMO
    vehicle type, or "pedestrian"), and its 3D box."""

    instance: int
    id: str
    class_name: str
    type: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw_rad: float


@dataclass(frozen=True)
class Frame:
    """One rendered view. rgb (H, W, 3) uint8; labels (H, W) uint8 class ids; depth (H, W)
    float32 m; instances (H, W) uint16, the `Placed.instance` of the actor each pixel shows
    (0: none); actors, every actor drawn."""

    rgb: np.ndarray
    labels: np.ndarray
    depth: np.ndarray
    instances: np.ndarray | None = None
    actors: tuple[Placed, ...] = ()


def look_rotation(direction: np.ndarray) -> np.ndarray:
    """4x4 rotation whose -z axis points along `direction` (how pyrender aims lights)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, -d)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(-d, x), -d
    return m


def _surface(mesh_cells: np.ndarray, class_id: int, roughness: float, wet: float, paint: np.ndarray | float):
    n = len(mesh_cells)
    out = np.empty((n, 4), np.float32)
    out[:, 0] = class_id / 255.0
    out[:, 1] = roughness
    out[:, 2] = wet
    out[:, 3] = paint
    return out


class _Instanced:
    """One instanced primitive: drawn once for all the poses given this frame."""

    def __init__(
        self,
        renderer: Renderer,
        mesh: MeshData,
        cells: np.ndarray,
        class_name: str,
        paint: np.ndarray,
        material,
    ) -> None:
        pr = renderer._pr
        a = mesh.arrays()
        spec = renderer.atlas.specs["actor"]
        self.prim = pr.Primitive(
            positions=a["positions"],
            normals=a["normals"],
            texcoord_0=np.full_like(a["uv0"], 0.5),
            texcoord_1=cell_origins(cells),
            indices=a["faces"],
            color_0=_surface(cells, classes.ID[class_name], spec.roughness, 0.0, paint),
            material=material,
            poses=np.eye(4)[None],
        )
        self.node = renderer.scene.add(pr.Mesh([self.prim]))
        self.node.mesh.is_visible = False
        renderer._label(self.node, class_name)
        self.poses: list[np.ndarray] = []

    def flush(self) -> None:
        """Upload this frame's poses (or hide the node when there are none)."""
        if not self.poses:
            self.node.mesh.is_visible = False
            return
        poses = np.stack(self.poses)
        self.poses = []
        self.node.mesh.is_visible = True
        if self.prim._vaid is None:  # not uploaded yet: pyrender will upload these
            self.prim.poses = poses
            return
        from OpenGL import GL  # noqa: PLC0415 - after compat.load() has set the platform

        data = np.ascontiguousarray(np.transpose(poses, [0, 2, 1]).reshape(-1), dtype=np.float32)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.prim._buffers[1])
        GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_DYNAMIC_DRAW)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        self.prim._poses = poses


class Renderer:
    """Draws a town's world and its traffic from the ego camera."""

    def __init__(
        self,
        world: World,
        atlas: Atlas,
        camera: Camera,
        *,
        antialias: str = "fxaa",
        shadows: bool = True,
        view_distance_m: float = 300.0,
    ) -> None:
        pr = compat.load(max_point_lights=POINT_LIGHTS, shadow_texels=SHADOW_TEX_PX)
        self._pr = pr
        self.world, self.atlas, self.camera = world, atlas, camera
        self.view_distance_m = view_distance_m
        if antialias not in ANTIALIAS_MODES:
            raise ValueError(f"antialias must be one of {', '.join(ANTIALIAS_MODES)}, got {antialias!r}")
        self.antialias = antialias
        self._samples = MSAA_SAMPLES if antialias == "msaa" else 0
        self._msaa: tuple[int, int, int] | None = None  # the colour pass's framebuffer
        # instance ids, kept for an actor as long as this Renderer lives
        self._instance_ids: dict[str, int] = {}
        self._placed: list[Placed] = []
        self.shadows = shadows
        self.scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[0.3, 0.3, 0.3])
        # clamp at the atlas border: wrapping would bleed the top row of cells into the bottom
        sampler = pr.Sampler(wrapS=pr.constants.GLTF.CLAMP_TO_EDGE, wrapT=pr.constants.GLTF.CLAMP_TO_EDGE)
        texture = pr.Texture(source=atlas.image, source_channels="RGB", sampler=sampler)
        glow = pr.Texture(source=atlas.glow, source_channels="RGB", sampler=sampler)
        self._world_mat = self._material(texture, glow)
        # vehicles and people: one material, as each wears its own paint (see paint_code)
        self._actor_mat = self._material(texture, glow)
        self._seg: dict = {}
        self._tiles = self._build_tiles(world)
        self._vehicle_groups: dict[tuple, _Instanced] = {}
        self._texture, self._glow = texture, glow
        self._person_groups: dict[tuple[int, int], _Instanced] = {}
        self._lamp_groups = {c: self._lamp_group(c) for c in ("r", "y", "g")}
        self._camera_node = self.scene.add(
            pr.PerspectiveCamera(
                yfov=camera.yfov_rad,
                aspectRatio=camera.width / camera.height,
                znear=camera.near_m,
                zfar=camera.far_m,
            )
        )
        self._sun = self.scene.add(pr.DirectionalLight(color=np.ones(3), intensity=1.0))
        self._lights: list = []
        self._draw: list = []
        self._shadow_draw: list = []
        self._focus = np.zeros(3)
        self._light_mats: tuple[np.ndarray, np.ndarray] | None = None
        self._shadow_key: tuple | None = None
        self._shadow_stale = True
        try:
            self._gl = pr.OffscreenRenderer(camera.width, camera.height)
        except Exception as err:  # pyrender raises assorted platform-specific errors here
            raise RenderError(
                f"cannot create an offscreen context on "
                f"{os.environ.get('PYOPENGL_PLATFORM')}: {err}. Install the system "
                "libraries with `bash tools/system-deps.sh`, or try "
                "PYOPENGL_PLATFORM=osmesa"
            ) from err
        shaders = str(resources.files("simdata.render") / "shaders")
        compat.hook(self._gl._renderer, self, shader_dir=shaders, shadow_half_m=SHADOW_HALF_M)

    # -- set-up ----------------------------------------------------------------------------
    def _material(self, texture, glow):
        return self._pr.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0],
            metallicFactor=0.0,
            roughnessFactor=0.8,
            emissiveFactor=[0.0, 0.0, 0.0],
            baseColorTexture=texture,
            emissiveTexture=glow,
        )

    def _label(self, node, class_name: str) -> None:
        cid = classes.ID[class_name]
        self._seg[node] = np.array([cid, cid, cid], dtype=np.uint8)

    def _build_tiles(self, world: World) -> list[tuple[object, object, np.ndarray]]:
        """Per tile, a node with every material and a far node without what is too thin to see."""
        by_tile: dict[tuple[int, int], list[tuple[str, MeshData]]] = {}
        for (name, tile), mesh in sorted(world.parts.items()):
            by_tile.setdefault(tile, []).append((name, mesh))
        out = []
        for tile, meshes in sorted(by_tile.items()):
            near = self._tile_node(meshes)
            far_meshes = [(name, mesh) for name, mesh in meshes if name not in THIN_MATERIALS]
            far = self._tile_node(far_meshes) if far_meshes else None
            out.append((near, far, np.array([(tile[0] + 0.5) * TILE_M, (tile[1] + 0.5) * TILE_M])))
        return out

    def _tile_node(self, meshes: list[tuple[str, MeshData]]):
        """One node drawing all `meshes` (of one tile) in one call."""
        arrays = {k: [] for k in ("positions", "normals", "uv0", "cells", "faces", "surface")}
        count = 0
        for name, mesh in meshes:
            a = mesh.arrays()
            spec = self.atlas.specs[name]
            cells = a["cells"] + self.atlas.offsets[name]
            for key in ("positions", "normals", "uv0"):
                arrays[key].append(a[key])
            arrays["cells"].append(cells)
            arrays["faces"].append(a["faces"] + count)
            arrays["surface"].append(
                _surface(cells, classes.ID[MATERIAL_CLASS[name]], spec.roughness, spec.wet_darkening, 0.0)
            )
            count += len(a["positions"])
        merged = {k: np.concatenate(v) for k, v in arrays.items()}
        prim = self._pr.Primitive(
            positions=merged["positions"],
            normals=merged["normals"],
            texcoord_0=merged["uv0"],
            texcoord_1=cell_origins(merged["cells"]),
            color_0=merged["surface"],
            indices=merged["faces"],
            material=self._world_mat,
        )
        node = self.scene.add(self._pr.Mesh([prim]))
        self._label(node, "Building")  # unused: the label pass reads ids per vertex
        return node

    def _actor_mesh(
        self, parts: dict[str, MeshData], names: dict[str, str]
    ) -> tuple[MeshData, np.ndarray, np.ndarray]:
        """Merge actor parts; returns mesh, atlas cells and paint flags per vertex."""
        mesh, cells, paint = MeshData(), [], []
        for part, cell_name in names.items():
            piece = parts[part]
            if piece.empty:
                continue
            mesh.extend(piece)
            n = sum(len(p) for p in piece.positions)
            cells.append(np.full(n, self.atlas.cell("actor", ACTOR_CELLS.index(cell_name))))
            paint.append(np.full(n, PART_CODES.get(cell_name, 0.0)))
        return mesh, np.concatenate(cells), np.concatenate(paint)

    def _vehicle_group(self, shape_key: tuple) -> _Instanced:
        """One draw for every vehicle of a shape; each wears its own paint (see paint_code)."""
        group = self._vehicle_groups.get(shape_key)
        if group is None:
            parts = actors.vehicle_shape(*shape_key)
            mesh, cells, paint = self._actor_mesh(
                parts,
                {
                    "body": "paint",
                    "glass": "glass",
                    "rubber": "tyre",
                    "headlight": "headlight",
                    "taillight": "taillight",
                    "shadow": "tyre",
                    "rider": "trousers1",
                    "skin": "skin1",
                },
            )
            group = _Instanced(self, mesh, cells, "Vehicles", paint, self._actor_mat)
            self._vehicle_groups[shape_key] = group
        return group

    def _person_group(self, variant: int, stride: int) -> _Instanced:
        """One draw for every person of a look (trousers and skin) and stride; each wears
        its own shirt colour (see paint_code)."""
        group = self._person_groups.get((variant, stride))
        if group is None:
            mesh, cells, paint = self._actor_mesh(
                actors.person_shape(stride=stride),
                {
                    "shirt": "paint",
                    "trousers": f"trousers{variant % N_TROUSERS}",
                    "skin": f"skin{variant % N_SKINS}",
                },
            )
            group = _Instanced(self, mesh, cells, "Pedestrian", paint, self._actor_mat)
            self._person_groups[(variant, stride)] = group
        return group

    def _lamp_group(self, colour: str) -> _Instanced:
        mesh = MeshData()
        add_box(mesh, (0.16, 0.0, 0.0), (0.03, 0.2, 0.2))
        cells = np.full(
            sum(len(p) for p in mesh.positions), self.atlas.cell("actor", ACTOR_CELLS.index(f"lamp_{colour}"))
        )
        material = self._material(self._texture, self._glow)
        material.emissiveFactor = np.full(3, 2.0)
        return _Instanced(self, mesh, cells, "TrafficLight", np.zeros(len(cells)), material)

    # -- per frame -------------------------------------------------------------------------
    @staticmethod
    def _near(eye: np.ndarray, fwd: np.ndarray, xy, radius: float) -> float | None:
        dx, dy = xy[0] - eye[0], xy[1] - eye[1]
        dist = math.hypot(dx, dy)
        if dist > radius or dx * fwd[0] + dy * fwd[1] < -10.0:
            return None
        return dist

    def _cull(self, eye: np.ndarray, fwd: np.ndarray, focus: np.ndarray) -> tuple[list, list]:
        """Tiles to draw (near first, so the depth test rejects more), and those casting shadows into view."""
        reach = self.view_distance_m + TILE_M * 0.75
        visible, shadow = [], []
        for near, far, centre in self._tiles:
            d = centre - eye
            dist = float(np.hypot(*d))
            if dist < reach and (dist < TILE_M or float(d @ fwd) > -TILE_M * 0.75):
                # tiles wholly beyond LOD_M drop poles, signs and paint: under a pixel there
                node = far if dist - TILE_M * 0.71 > LOD_M else near
                if node is not None:
                    visible.append((dist, node))
            if max(abs(centre[0] - focus[0]), abs(centre[1] - focus[1])) < SHADOW_HALF_M + TILE_M * 0.6:
                # thin things cast thin shadows; paint casts none. Buildings, walls and trees do.
                if far is not None:
                    shadow.append(far)
        visible.sort(key=lambda item: item[0])
        return [node for _, node in visible], shadow

    def instance_id(self, actor_id: str) -> int:
        """The instance id of an actor: 1, 2, ... in the order actors are first drawn, kept
        for as long as this Renderer lives (after 65535 actors the numbering starts again)."""
        iid = self._instance_ids.get(actor_id)
        if iid is None:
            if len(self._instance_ids) >= MAX_INSTANCES:
                self._instance_ids.clear()
            iid = self._instance_ids[actor_id] = len(self._instance_ids) + 1
        return iid

    def _place_actors(self, snapshot: Snapshot, eye, fwd, light: Lighting) -> list:
        ego = snapshot.ego.id if snapshot.ego is not None else None
        near = []
        for v in snapshot.vehicles:
            if v.id != ego:
                dist = self._near(eye, fwd, v.center, VEHICLE_RANGE_M)
                if dist is not None:
                    near.append((dist, v))
        near.sort(key=lambda item: item[0])
        placed = self._placed = []
        for _, v in near:
            kind = v.type if v.type in actors.VEHICLE_KINDS else "passenger"
            shape = (kind, round(v.length_m, 1), round(v.width_m, 1), round(v.height_m, 1))
            iid = self.instance_id(v.id)
            lamps = (
                (actors.HEADLIGHTS_ON | actors.TAILLIGHTS_ON) if light.night > 0.25 and not v.parked else 0
            )
            if v.braking:
                lamps |= actors.TAILLIGHTS_ON
            pose = actors.pose_matrix(*v.center, v.yaw_rad)
            # read back by the shaders (they restore [0, 0, 0, 1])
            pose[3, :3] = iid, lamps, paint_code(actors.PAINTS[actors.paint_index(v.id)])
            self._vehicle_group(shape).poses.append(pose)
            placed.append(
                Placed(
                    iid, v.id, "Vehicles", v.type, v.center, (v.length_m, v.width_m, v.height_m), v.yaw_rad
                )
            )
        persons = [
            p for p in snapshot.persons if self._near(eye, fwd, p.position, PERSON_RANGE_M) is not None
        ]
        ground = self.world.ground_z(np.array([p.position for p in persons]).reshape(-1, 2))
        for p, z in zip(persons, ground, strict=True):
            iid = self.instance_id(p.id)
            stride = actors.stride_of(p.id, p.speed_mps, snapshot.time_s)
            low, high = actors.bounds(actors.person_shape(stride=stride))
            pose = actors.pose_matrix(p.position[0], p.position[1], float(z), p.yaw_rad)
            centre = pose[:3, :3] @ ((low + high) / 2.0) + pose[:3, 3]
            look = actors.clothes_index(p.id)
            pose[3, 0], pose[3, 2] = iid, paint_code(actors.CLOTHES[look])
            self._person_group(look % PERSON_LOOKS, stride).poses.append(pose)
            placed.append(
                Placed(
                    iid,
                    p.id,
                    "Pedestrian",
                    "pedestrian",
                    tuple(float(c) for c in centre),
                    tuple(high - low),
                    p.yaw_rad,
                )
            )
        offsets = {"r": 0.3, "y": 0.0, "g": -0.3}
        for head in self.world.signals:
            if self._near(eye, fwd, head.position, HEAD_RANGE_M) is None:
                continue
            state = snapshot.lights.get(head.tls, "")
            signal = state[head.link_index].lower() if head.link_index < len(state) else "o"
            base = actors.pose_matrix(*head.position, head.yaw_rad)
            for colour in {"r": "r", "y": "y", "g": "g", "u": "ry", "s": "r"}.get(signal, ""):
                pose = base.copy()
                pose[2, 3] += offsets[colour]
                self._lamp_groups[colour].poses.append(pose)
        groups = [
            *self._vehicle_groups.values(),
            *self._person_groups.values(),
            *self._lamp_groups.values(),
        ]
        for group in groups:
            group.flush()
        self._draw.extend(g.node for g in groups if g.node.mesh.is_visible)
        return near

    def _set_lighting(self, light: Lighting, pose: np.ndarray, near_vehicles: list) -> None:
        pr = self._pr
        self.scene.set_pose(self._sun, look_rotation(np.asarray(light.sun_direction)))
        self._sun.light.color = np.asarray(light.sun_rgb, dtype=np.float64)
        self._sun.light.intensity = float(light.sun_intensity)
        self.scene.ambient_light = np.asarray(light.ambient_rgb, dtype=np.float64)
        self._world_mat.metallicFactor = float(light.wetness)
        self._world_mat.emissiveFactor = np.full(3, 0.9 * float(light.night))
        for node in self._lights:
            self.scene.remove_node(node)
        self._lights = []
        eye = pose[:3, 3]
        if light.street_lamps_on and len(self.world.lamps):
            d = np.linalg.norm(self.world.lamps[:, :2] - eye[:2], axis=1)
            for i in np.argsort(d)[:POINT_LIGHTS]:
                m = np.eye(4)
                m[:3, 3] = self.world.lamps[i]
                self._lights.append(
                    self.scene.add(
                        pr.PointLight(color=np.array([1.0, 0.82, 0.55]), intensity=LAMP_INTENSITY), pose=m
                    )
                )
        if light.night > 0.25:
            fwd, right = -pose[:3, 2], pose[:3, 0]
            for side in (-0.75, 0.75):
                m = look_rotation(fwd + np.array([0.0, 0.0, -0.12]))
                m[:3, 3] = eye + right * side + np.array([0.0, 0.0, -0.85])
                self._lights.append(
                    self.scene.add(
                        pr.SpotLight(
                            color=np.array([1.0, 0.95, 0.85]),
                            intensity=HEADLIGHT_INTENSITY,
                            innerConeAngle=0.15,
                            outerConeAngle=0.42,
                        ),
                        pose=m,
                    )
                )
            for _, v in near_vehicles[:2]:
                f = np.array([math.cos(v.yaw_rad), math.sin(v.yaw_rad), -0.08])
                m = look_rotation(f)
                m[:3, 3] = [v.center[0] + f[0] * v.length_m / 2, v.center[1] + f[1] * v.length_m / 2, 0.7]
                self._lights.append(
                    self.scene.add(
                        pr.SpotLight(
                            color=np.array([1.0, 0.95, 0.85]),
                            intensity=HEADLIGHT_INTENSITY * 0.8,
                            innerConeAngle=0.2,
                            outerConeAngle=0.5,
                        ),
                        pose=m,
                    )
                )

    def render(
        self,
        snapshot: Snapshot,
        pose: np.ndarray,
        light: Lighting,
        *,
        seed: int = 0,
        timings: dict[str, float] | None = None,
    ) -> Frame:
        """The view from camera `pose` (4x4 world-from-camera, OpenGL axes) of `snapshot` under `light`.

        `timings`, if given, receives seconds spent per stage (scene, labels_depth, rgb,
        antialias, weather).
        """
        compat.ACTIVE[0] = self
        try:
            return self._render(snapshot, pose, light, seed, timings)
        finally:
            compat.ACTIVE[0] = None

    def _render(self, snapshot, pose, light, seed, timings) -> Frame:
        pr = self._pr
        t0 = time.perf_counter()
        if self._gl is None:
            raise RenderError("this Renderer is closed")
        # instance poses are uploaded below, before pyrender makes its context current: with
        # several Renderers in one process, this one's context must be current first
        self._gl._platform.make_current()
        self.scene.set_pose(self._camera_node, pose)
        eye = pose[:2, 3]
        fwd = -pose[:2, 2] / max(float(np.linalg.norm(pose[:2, 2])), 1e-9)
        # The shadow map holds the static world only, around a focus snapped to a grid, so it
        # is redrawn only when the view moves on or the sun turns; vehicles get contact shadows.
        ahead = eye + fwd * 0.6 * SHADOW_HALF_M
        focus = np.round(ahead / SHADOW_SNAP_M) * SHADOW_SNAP_M
        key = (float(focus[0]), float(focus[1]), *np.round(np.asarray(light.sun_direction), 2).tolist())
        if key != self._shadow_key:
            self._shadow_key, self._shadow_stale, self._light_mats = key, True, None
            self._focus = np.array([focus[0], focus[1], 0.0])
        self._draw, self._shadow_draw = self._cull(eye, fwd, self._focus[:2])
        near = self._place_actors(snapshot, eye, fwd, light)
        self._set_lighting(light, pose, near)
        flags = pr.RenderFlags.NONE
        if self.shadows and light.sun_intensity > 0.05 and light.night < 0.5:
            flags |= pr.RenderFlags.SHADOWS_DIRECTIONAL
        t1 = time.perf_counter()
        seg, depth = self._gl.render(self.scene, flags=pr.RenderFlags.SEG, seg_node_map=self._seg)
        labels = seg[:, :, 0].copy()
        labels[depth == 0] = classes.ID["Sky"]
        instances = (seg[:, :, 1].astype(np.uint16) << 8) | seg[:, :, 2]
        t2 = time.perf_counter()
        inner = self._gl._renderer
        if self._samples:
            # the colour pass draws into its own multisampled framebuffer, with its own depth
            if self._msaa is None:
                self._msaa = compat.multisampled_framebuffer(inner, self._samples)
            with compat.drawing_into(inner, self._msaa[0]):
                color, _ = self._gl.render(self.scene, flags=flags)
        else:
            self._labels_drawn = True  # reuse the label pass's depth (see compat.hook)
            try:
                color, _ = self._gl.render(self.scene, flags=flags)
            finally:
                self._labels_drawn = False
        color = np.ascontiguousarray(color)
        t3 = time.perf_counter()
        if self.antialias == "fxaa":
            color = fxaa(color, geometry_edges(labels, instances, depth))
        t4 = time.perf_counter()
        rgb = compose(
            color,
            depth,
            light,
            fy=self.camera.fx,
            cy=self.camera.height / 2.0,
            rng=np.random.default_rng(seed),
            # the sky follows the pose drawn
            elevation_rad=Camera.view_elevation_rad(pose),
            pose=pose,
            time_s=snapshot.time_s,
        )
        if timings is not None:
            t5 = time.perf_counter()
            for stage, dt in (
                ("scene", t1 - t0),
                ("labels_depth", t2 - t1),
                ("rgb", t3 - t2),
                ("antialias", t4 - t3),
                ("weather", t5 - t4),
            ):
                timings[stage] = timings.get(stage, 0.0) + dt
        return Frame(rgb=rgb, labels=labels, depth=depth, instances=instances, actors=tuple(self._placed))

    def close(self) -> None:
        """Release the GL context. Safe to call twice."""
        if getattr(self, "_gl", None) is not None:
            self._msaa = None  # freed with the context
            self._gl.delete()
            self._gl = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
