"""The render layer: the only OpenGL code. The ego camera drawn offscreen with pyrender.

- `renderer`: RGB, exact labels, instance ids and depth of one view of a world and a
  traffic snapshot (shaders in `shaders/`).
- `compat`: the patches pyrender 0.1.45 needs, applied once, with a version check.
- `weather`: CARLA-style weather and time of day, lighting, and the compositing of sky,
  fog, rain and noise onto the colour pass (numpy; no OpenGL).
- `antialias`: FXAA on the CPU, after the colour pass.

It stands on the world and town layers and the shared vocabulary.
"""
