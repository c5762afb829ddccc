"""The world layer: everything that stands in a town, as meshes, with no OpenGL.

- `geometry`: mesh-building primitives (`MeshData`, extrusions, boxes, cylinders).
- `ground`: a SUMO town's roads, markings, kerbed sidewalks and terrain, merged per tile.
- `roadside`: buildings, walls, fences, trees, lamps, lights and signs along the roads.
- `motorway`: the static world of a highway-env scene.
- `actors`: the shapes of vehicles and pedestrians.
- `textures` and `materials`: procedural textures and the one texture atlas of a town.
- `kinds`: the two kinds of town (SUMO and highway-env) behind one `TownKind` protocol.

It stands on the town layer and the shared vocabulary; the renderer draws what it builds.
"""
