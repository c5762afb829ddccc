"""The town layer: what a town is and how its traffic runs, with no 3D geometry and no OpenGL.

- `recipe`: the typed town styles (TOML files in the top-level `towns` package).
- `network`: a pure-data model of a road network read from SUMO's .net.xml.
- `plainnet` and `sumo`: street grids as SUMO plain XML, and SUMO's command-line tools.
- `build`: builds town folders (network, demand, town.json), atomically and reproducibly.
- `traffic`: a SUMO town's traffic through libsumo, as per-step snapshots.
- `highway`: highway-env scenes as lanes and as traffic with the same snapshots.

It stands only on the shared vocabulary (`simdata.classes`, `simdata.camera`,
`simdata.snapshot`, `simdata.folders`, `simdata.seeds`).
"""
