"""pyrender on this stack: the OpenGL platform, and every change simdata makes to pyrender 0.1.45.

pyrender 0.1.45 predates numpy 2 and current PyOpenGL, and it was not written for a
software rasteriser. Everything simdata changes in it is here, written against that one
version (checked when it is loaded) and applied once per process by `load()`; `hook()`
steers one renderer. Nothing else in simdata touches pyrender's internals.

EGL is the default platform and OSMesa the fallback; `PYOPENGL_PLATFORM` (egl | osmesa)
forces one.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import subprocess
import sys
from collections.abc import Iterator

import numpy as np

PYRENDER_VERSION = "0.1.45"
PLATFORMS = ("egl", "osmesa")
_PYRENDER = None
# the simdata Renderer drawing right now, which the GL patches steer (set by Renderer.render)
ACTIVE: list = [None]


class RenderError(RuntimeError):
    """No OpenGL platform works, or rendering failed."""


def _probe(platform: str) -> bool:
    """Whether `platform` can make an offscreen context (tried in a child process)."""
    code = (
        f"import os; os.environ['PYOPENGL_PLATFORM']={platform!r}\n"
        "import pyrender; r=pyrender.OffscreenRenderer(8, 8); r.delete()"
    )
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def select_platform() -> str:
    """The OpenGL platform: $PYOPENGL_PLATFORM if set, else EGL if it works, else OSMesa."""
    chosen = os.environ.get("PYOPENGL_PLATFORM")
    if chosen:
        if chosen not in PLATFORMS:
            raise RenderError(f"PYOPENGL_PLATFORM={chosen!r} is not supported; use one of {PLATFORMS}")
        return chosen
    for platform in PLATFORMS:
        if _probe(platform):
            os.environ["PYOPENGL_PLATFORM"] = platform
            return platform
    raise RenderError(
        "no OpenGL platform works: EGL and OSMesa both failed. Install the system "
        "libraries with `bash tools/system-deps.sh` (libegl1 libegl-mesa0 "
        "libgl1-mesa-dri libosmesa6), or set PYOPENGL_PLATFORM"
    )


def load(*, max_point_lights: int, shadow_texels: int):
    """pyrender on the chosen platform, patched (once per process) for this stack.

    `max_point_lights`: lights the scene may hold; `shadow_texels`: the shadow map's size.
    """
    global _PYRENDER
    if _PYRENDER is not None:
        return _PYRENDER
    platform = select_platform()
    if not hasattr(np, "infty"):
        np.infty = np.inf  # pyrender 0.1.45 still uses the alias numpy 2 removed
    try:
        import pyrender  # noqa: PLC0415 - needs PYOPENGL_PLATFORM set first
        import pyrender.renderer as prenderer  # noqa: PLC0415 - as pyrender above
    except ImportError as err:
        raise RenderError(f"cannot import pyrender on {platform}: {err}; run `make setup`") from err
    if pyrender.__version__ != PYRENDER_VERSION:
        raise RenderError(
            f"pyrender {pyrender.__version__} is installed; simdata's patches are written for "
            f"{PYRENDER_VERSION}: run `make setup`, or `pip install pyrender=={PYRENDER_VERSION}`"
        )
    if platform == "osmesa":
        _stabilise_osmesa_context_key()
    else:
        _share_egl_display()
    prenderer.MAX_N_LIGHTS = max(prenderer.MAX_N_LIGHTS, max_point_lights)
    _patch_gl(prenderer)
    _ordered_scene_nodes(pyrender.Scene)
    # the shadow map covers only the view's surroundings; pyrender's 2048 texels cost a
    # 4-megapixel depth pass per frame on a software rasteriser
    import pyrender.light as plight  # noqa: PLC0415 - as pyrender above

    plight.SHADOW_TEX_SZ = prenderer.SHADOW_TEX_SZ = shadow_texels
    _PYRENDER = pyrender
    return pyrender


def _ordered_scene_nodes(scene_class) -> None:
    """List a pyrender scene's meshes and lights in the order they were added.

    pyrender keeps them in sets, which iterate in an order set by memory addresses, so the
    lights were bound, and summed by the shader, in an order that changed from run to run:
    a last-bit difference that now and then rounded one RGB value the other way (1 pixel
    in about 200 frames). Equally distant meshes were drawn in a changing order too."""
    counter = itertools.count()
    add_node = scene_class.add_node

    def add_in_order(self, node, parent_node=None):
        node._added = next(counter)
        return add_node(self, node, parent_node)

    def listed(*sets):
        return property(lambda self: sorted(set().union(*(getattr(self, s) for s in sets)), key=_added))

    scene_class.add_node = add_in_order
    scene_class.mesh_nodes = listed("_mesh_nodes")
    scene_class.point_light_nodes = listed("_point_light_nodes")
    scene_class.spot_light_nodes = listed("_spot_light_nodes")
    scene_class.directional_light_nodes = listed("_directional_light_nodes")
    scene_class.light_nodes = listed("_point_light_nodes", "_spot_light_nodes", "_directional_light_nodes")


def _added(node) -> int:
    return node._added


def _patch_gl(prenderer) -> None:
    """Module-level GL calls of pyrender's renderer that the active Renderer steers:
    its multisampling choice, and keeping the label pass's depth for the colour pass."""
    storage, clear, depth_func = (
        prenderer.glRenderbufferStorageMultisample,
        prenderer.glClear,
        prenderer.glDepthFunc,
    )

    def multisample(target, samples, fmt, width, height):
        # pyrender's own framebuffer takes the label pass, which must not be multisampled
        # (a resolve would blend ids); the colour pass draws into the Renderer's own
        storage(target, 0 if ACTIVE[0] is not None else samples, fmt, width, height)

    def reusing_depth() -> bool:
        return ACTIVE[0] is not None and ACTIVE[0]._reuse_depth

    prenderer.glRenderbufferStorageMultisample = multisample
    _fast_uniforms()
    prenderer.glClear = lambda mask: clear(mask & ~prenderer.GL_DEPTH_BUFFER_BIT if reusing_depth() else mask)
    prenderer.glDepthFunc = lambda func: depth_func(prenderer.GL_LEQUAL if reusing_depth() else func)


def _fast_uniforms() -> None:
    """pyrender sets ~20 uniforms per draw, each a glGetUniformLocation plus a checked
    PyOpenGL call; that Python overhead cost more than drawing. Cache each program's
    locations and call the raw GL entry points."""
    from OpenGL.raw.GL.VERSION import GL_2_0 as gl  # noqa: PLC0415 - once the platform is set
    from pyrender.shader_program import ShaderProgram  # noqa: PLC0415 - once the platform is set

    c_float_p = ctypes.POINTER(ctypes.c_float)
    vec_f = {1: gl.glUniform1f, 2: gl.glUniform2f, 3: gl.glUniform3f, 4: gl.glUniform4f}
    vec_i = {1: gl.glUniform1i, 2: gl.glUniform2i, 3: gl.glUniform3i, 4: gl.glUniform4i}
    matrices = {3: gl.glUniformMatrix3fv, 4: gl.glUniformMatrix4fv}

    def set_uniform(self, name, value, unsigned=False):
        cache = self.__dict__.setdefault("_locations", {})
        loc = cache.get(name)
        if loc is None:
            loc = cache[name] = gl.glGetUniformLocation(self._program_id, name.encode())
        if loc == -1:
            return  # not used by this shader (pyrender sets every uniform it knows)
        if isinstance(value, np.ndarray):
            if value.ndim == 2:
                m = np.ascontiguousarray(value, dtype=np.float32)
                matrices[m.shape[0]](loc, 1, True, m.ctypes.data_as(c_float_p))
            elif np.issubdtype(value.dtype, np.integer):
                vec_i[value.shape[0]](loc, *(int(v) for v in value))
            else:
                vec_f[value.shape[0]](loc, *(float(v) for v in value))
        elif isinstance(value, bool | int):
            gl.glUniform1i(loc, int(value))
        else:
            gl.glUniform1f(loc, float(value))

    ShaderProgram.set_uniform = set_uniform


def _share_egl_display() -> None:
    """Every pyrender context on EGL uses the one default display, and pyrender terminates it
    when any context is deleted, breaking all the others. Terminate it with the last one, so
    several Renderers (several environments in one process) can live side by side."""
    from pyrender.platforms import egl  # noqa: PLC0415 - once the platform is set

    live = [0]
    init = egl.EGLPlatform.init_context

    def init_context(self):
        init(self)
        live[0] += 1

    def delete_context(self):
        from OpenGL.EGL import eglDestroyContext, eglTerminate  # noqa: PLC0415 - EGL only

        if self._egl_display is None:
            return
        if self._egl_context is not None:
            eglDestroyContext(self._egl_display, self._egl_context)
            self._egl_context = None
        live[0] -= 1
        if live[0] <= 0:
            eglTerminate(self._egl_display)
        self._egl_display = None

    egl.EGLPlatform.init_context = init_context
    egl.EGLPlatform.delete_context = delete_context


def _stabilise_osmesa_context_key() -> None:
    """On OSMesa with PyOpenGL >= 3.1.4, getContext() returns a new pointer object on every
    call and pyrender keys its shader cache on it, recompiling shaders on every draw. Key it
    on the pointer's address instead."""
    from OpenGL import contextdata  # noqa: PLC0415 - once the platform is set

    original = contextdata.getContext

    def stable(context=None):
        ctx = original(context)
        if isinstance(ctx, int):
            return ctx
        return ctypes.cast(ctx, ctypes.c_void_p).value  # the pointer's address

    contextdata.getContext = stable


def hook(inner, renderer, *, shader_dir: str, shadow_half_m: float) -> None:
    """Steer one pyrender renderer (`inner`, an OffscreenRenderer's) for a simdata Renderer:
    our shaders from `shader_dir`, our draw list, a shadow map reaching `shadow_half_m` each
    way that follows the view and is redrawn only when stale, the label pass's depth kept
    for the colour pass, and our framebuffer readback. Reads and sets these attributes of
    `renderer`: _pr, _draw, _shadow_draw, _in_shadow_pass, _shadow_stale, _light_mats,
    _focus, _labels_drawn, _reuse_depth, _lights (point and spot light nodes), camera."""
    pr = renderer._pr
    from pyrender import renderer as prenderer  # noqa: PLC0415 - loaded by load()
    from pyrender.shader_program import ShaderProgramCache  # noqa: PLC0415 - loaded by load()

    stock = os.path.join(os.path.dirname(prenderer.__file__), "shaders")

    class WorldShaders(ShaderProgramCache):
        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            mine = fragment_shader in ("mesh.frag", "segmentation.frag")
            self.shader_dir = shader_dir if mine else stock
            if fragment_shader == "mesh.frag" and renderer._lights:
                # the point and spot light loops cost llvmpipe about as much as all the
                # rest of the shader even when they run zero times, so the world shader
                # has them only in a variant for frames that hold such lights
                defines = {**(defines or {}), "LOCAL_LIGHTS": 1}
            return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)

    inner._program_cache = WorldShaders()

    def light_matrices(scene, light_node, flags):
        if renderer._light_mats is None:
            pose = scene.get_pose(light_node).copy()
            pose[:3, 3] = renderer._focus + pose[:3, 2] * 500.0
            P = pr.OrthographicCamera(
                xmag=shadow_half_m, ymag=shadow_half_m, znear=1.0, zfar=1000.0
            ).get_projection_matrix()
            renderer._light_mats = (np.linalg.inv(pose), P)
        return renderer._light_mats

    inner._get_light_cam_matrices = light_matrices
    # pyrender sorts every node of the scene on every pass; we already know what to draw,
    # and the shadow pass needs only what stands near the shadow map's focus
    shadow_pass = inner._shadow_mapping_pass

    def shadow_mapping_pass(scene, light_node, flags):
        if not renderer._shadow_stale:
            return  # the map from an earlier frame still holds: same focus, same sun
        renderer._shadow_stale = False
        renderer._in_shadow_pass = True
        try:
            shadow_pass(scene, light_node, flags)
        finally:
            renderer._in_shadow_pass = False

    inner._shadow_mapping_pass = shadow_mapping_pass
    # Depth pre-pass for free: the label pass runs first, and the colour pass keeps its
    # depth and tests with <=, so each pixel runs the costly shader once, not once per layer.
    forward = inner._forward_pass
    # pyrender binds every light's uniforms again for every primitive it draws (at night,
    # eleven lights: 11 ms a frame). A program keeps its uniforms, so in one pass each
    # program needs them once; only the sun's shadow map is bound again each time, as
    # texture units are handed out anew for every primitive.
    bind_lighting = inner._bind_lighting
    lit_programs: set[int] = set()
    # the pass's sun when each program's lights may be bound once, else None: with more
    # lights than the shader holds, pyrender picks the nearest per node
    pass_sun: list = [None]

    def bind_lighting_once(scene, program, node, flags):
        sun = pass_sun[0]
        if sun is None or id(program) not in lit_programs:
            lit_programs.add(id(program))
            bind_lighting(scene, program, node, flags)
        elif flags & pr.RenderFlags.SHADOWS_DIRECTIONAL:
            inner._bind_texture(sun.light.shadow_texture, "directional_lights[0].shadow_map", program)

    inner._bind_lighting = bind_lighting_once

    def forward_pass(scene, flags, seg_node_map=None):
        renderer._reuse_depth = renderer._labels_drawn and not flags & pr.RenderFlags.SEG
        lit_programs.clear()
        suns = scene.directional_light_nodes
        few = (
            len(suns) == 1
            and len(scene.point_light_nodes) <= prenderer.MAX_N_LIGHTS
            and len(scene.spot_light_nodes) <= prenderer.MAX_N_LIGHTS
        )
        pass_sun[0] = suns[0] if few else None
        try:
            return forward(scene, flags, seg_node_map=seg_node_map)
        finally:
            renderer._reuse_depth = False

    inner._forward_pass = forward_pass
    camera = renderer.camera
    inner._read_main_framebuffer = lambda scene, flags: read_framebuffer(
        inner, bool(flags & pr.RenderFlags.SEG), camera.near_m, camera.far_m
    )
    renderer._reuse_depth = False
    renderer._labels_drawn = False
    inner._sorted_mesh_nodes = lambda scene: (
        renderer._shadow_draw if renderer._in_shadow_pass else renderer._draw
    )
    renderer._in_shadow_pass = False


def read_framebuffer(inner, seg: bool, near_m: float, far_m: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Read back what a pass of `inner` drew: the label pass (`seg`) needs one channel and
    depth [m along the view axis, 0 where nothing was drawn]; the colour pass, which reuses
    that depth, needs only RGB."""
    from OpenGL import GL  # noqa: PLC0415 - after load() has chosen the platform

    width, height = inner._main_fb_dims
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb_ms)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, inner._main_fb)
    GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
    if seg:
        GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_DEPTH_BUFFER_BIT, GL.GL_NEAREST)
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb)
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    depth = None
    if seg:
        raw = GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
        window = np.frombuffer(raw, dtype=np.float32).reshape(height, width)[::-1]
        # window depth in [0, 1] -> distance along the view axis [m]; 1 means nothing drawn
        ndc = 2.0 * window - 1.0
        depth = (2.0 * near_m * far_m / (far_m + near_m - ndc * (far_m - near_m))).astype(np.float32)
        depth[window >= 1.0] = 0.0
    raw = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
    colour = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3)[::-1]
    return colour, depth


def multisampled_framebuffer(inner, samples: int) -> tuple[int, int, int]:
    """A framebuffer (id, colour and depth renderbuffers) of `inner`'s size with `samples`
    samples per pixel, for a colour pass apart from the label pass's framebuffer."""
    from OpenGL import GL  # noqa: PLC0415 - after load() has chosen the platform

    width, height = inner._main_fb_dims
    colour, depth = GL.glGenRenderbuffers(2)
    for buffer, fmt in ((colour, GL.GL_RGBA8), (depth, GL.GL_DEPTH_COMPONENT24)):
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, buffer)
        GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt, width, height)
    fb = GL.glGenFramebuffers(1)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
    for attachment, buffer in ((GL.GL_COLOR_ATTACHMENT0, colour), (GL.GL_DEPTH_ATTACHMENT, depth)):
        GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, attachment, GL.GL_RENDERBUFFER, buffer)
    if GL.glCheckFramebufferStatus(GL.GL_DRAW_FRAMEBUFFER) != GL.GL_FRAMEBUFFER_COMPLETE:
        raise RenderError(f"cannot make a {samples}x multisampled framebuffer; use antialias='fxaa'")
    return fb, colour, depth


@contextlib.contextmanager
def drawing_into(inner, framebuffer: int) -> Iterator[None]:
    """Have `inner`'s passes draw into `framebuffer` instead of its own, for the block."""
    own = inner._main_fb_ms
    inner._main_fb_ms = framebuffer
    try:
        yield
    finally:
        inner._main_fb_ms = own
