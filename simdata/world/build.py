"""The static world of a SUMO town: its ground (simdata.world.ground) and what stands along
its roads (simdata.world.roadside), merged per tile. Pure geometry; no OpenGL."""

from __future__ import annotations

from simdata.town.network import Network
from simdata.town.recipe import Recipe
from simdata.world import roadside
from simdata.world.ground import Parts, World, build_markings, build_surfaces, plan_ground


def build_world(network: Network, recipe: Recipe, seed: int = 0) -> World:
    """The whole static world of a town."""
    parts = Parts()
    ground = plan_ground(network)
    build_surfaces(parts, ground, seed)
    build_markings(parts, network, ground.road)
    furniture = roadside.build_roadside(parts, network, ground, recipe, seed)
    meshes = {key: mesh for key, mesh in parts.meshes.items() if not mesh.empty}
    xmin, ymin, xmax, ymax = ground.area.bounds
    return World(
        parts=meshes,
        bounds=(xmin, ymin, xmax, ymax),
        lamps=furniture.lamps,
        signals=furniture.signals,
        buildings=furniture.buildings,
        seed=seed,
        raised=ground.sidewalk,
    )
