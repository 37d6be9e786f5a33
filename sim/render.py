"""Render a :class:`~sim.world.World` through a pinhole camera: RGB uint8 and metric z-depth float32.

moderngl on a headless EGL context (Mesa llvmpipe on CPU, the NVIDIA driver on
a GPU).  One off-screen framebuffer with two colour targets: RGBA8 for the
image and **R32F for depth**, which the fragment shader writes as the
view-space z along the optical axis in metres (so depth is exact to float32,
not recovered from the non-linear z-buffer); pixels that see no geometry are
sky and read +inf.

Conventions (OpenCV): pixel (u, v) has its centre at integer coordinates, u
right, v down; ``K`` is the usual 3x3 matrix.  The projection maps the image
row v to framebuffer row v, so the read-back needs no flip.

Poses: ``render(K, pose)`` takes either a 4x4 ``T_enu_optical`` (the camera's
optical frame in the world's ENU frame: columns are optical x/y/z axes and
the optical centre), or a tuple ``(position_ned, q_ned_optical)`` in the local
NED frame at home, as :func:`flights.common.frames.camera_pose_ned` returns.

Lighting is a sun (direction from the world, ENU), a sky/ground hemisphere
ambient, a static shadow map (the sun and the world do not move, so it is
rendered once), aerial haze towards the horizon colour, an exposure gain and
a filmic tone curve.  A GL context belongs to the thread that made it: make,
use and close a Renderer on one thread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flights.common.frames import R_NED_ENU, ned_to_enu, quat_to_rotmat
from sim.world import World

_VERTEX = """
#version 330
uniform mat4 u_clip_from_world;
uniform mat4 u_shadow_from_world;
uniform vec3 u_cam;            // camera centre, world ENU
uniform vec3 u_sun;            // towards the sun, world ENU
uniform vec3 u_sun_colour;
uniform vec3 u_sky_colour;
uniform vec3 u_ground_colour;
in vec3 in_pos;
in vec3 in_nrm;
in vec2 in_uv;
in float in_layer;
in vec3 in_tint;
out vec3 v_sun;                // tint * sun light reaching the surface (before shadowing)
out vec3 v_ambient;            // tint * sky/ground hemisphere light
out vec2 v_uv;
flat out float v_layer;
out vec3 v_shadow;
void main() {
    vec4 p = vec4(in_pos, 1.0);
    gl_Position = u_clip_from_world * p;  // clip w = optical z (the projection's last row is 0 0 1 0)
    // Lighting per vertex: the city's faces are flat, so this equals per-pixel lighting at a fraction
    // of the cost on a CPU rasteriser; only the shadow test runs per pixel.
    vec3 n = normalize(in_nrm);
    if (dot(n, u_cam - in_pos) < 0.0) n = -n;  // two-sided lighting for thin or badly wound meshes
    float hemi = 0.5 + 0.5 * n.z;
    v_sun = in_tint * u_sun_colour * max(dot(n, u_sun), 0.0);
    v_ambient = in_tint * (u_sky_colour * hemi + u_ground_colour * (1.0 - hemi));
    v_uv = in_uv;
    v_layer = in_layer;
    v_shadow = (u_shadow_from_world * p).xyz * 0.5 + 0.5;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2DArray u_tex;
uniform sampler2DShadow u_shadow_map;
uniform vec4 u_k;              // fx, fy, cx, cy
uniform vec3 u_haze_colour;
uniform float u_haze;          // 1/m
uniform float u_exposure;
uniform float u_shadows;       // 0 or 1
in vec3 v_sun;
in vec3 v_ambient;
in vec2 v_uv;
flat in float v_layer;
in vec3 v_shadow;
layout(location = 0) out vec4 f_colour;
layout(location = 1) out float f_depth;

vec3 tonemap(vec3 x) {  // a filmic curve (Hejl/Burgess-Dawson style), output roughly sRGB
    x = max(vec3(0.0), x - 0.004);
    return (x * (6.2 * x + 0.5)) / (x * (6.2 * x + 1.7) + 0.06);
}

void main() {
    vec3 albedo = texture(u_tex, vec3(v_uv, v_layer)).rgb;
    albedo *= albedo;  // ~sRGB to linear
    // gl_FragCoord.w is the interpolated 1/w_clip = 1/z_optical: exact metric z-depth without another varying
    float z = 1.0 / gl_FragCoord.w;
    float lit = 1.0;
    if (u_shadows > 0.5) {
        lit = texture(u_shadow_map, vec3(v_shadow.xy, v_shadow.z - 0.0008));
    }
    vec3 c = albedo * (v_sun * lit + v_ambient);
    vec2 ray = (gl_FragCoord.xy - 0.5 - u_k.zw) / u_k.xy;
    float x = z * sqrt(1.0 + dot(ray, ray)) * u_haze;  // distance in haze lengths
    c = mix(c, u_haze_colour, x / (1.0 + x));  // aerial perspective (a cheap rational stand-in for 1 - exp(-x))
    f_colour = vec4(tonemap(c * u_exposure), 1.0);
    f_depth = z;
}
"""

_SKY_VERTEX = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 1.0, 1.0); }  // at the far plane: drawn only where nothing else is
"""

_SKY_FRAGMENT = """
#version 330
uniform mat3 u_world_from_optical;
uniform vec4 u_k;              // fx, fy, cx, cy
uniform vec3 u_sun;
uniform vec3 u_zenith_colour;
uniform vec3 u_haze_colour;
uniform float u_exposure;
layout(location = 0) out vec4 f_colour;
layout(location = 1) out float f_depth;
vec3 tonemap(vec3 x) {
    x = max(vec3(0.0), x - 0.004);
    return (x * (6.2 * x + 0.5)) / (x * (6.2 * x + 1.7) + 0.06);
}
void main() {
    vec2 uv = gl_FragCoord.xy - 0.5;
    vec3 d = normalize(u_world_from_optical * vec3((uv.x - u_k.z) / u_k.x, (uv.y - u_k.w) / u_k.y, 1.0));
    float up = max(d.z, 0.0);
    vec3 c = mix(u_haze_colour, u_zenith_colour, pow(up, 0.45));
    float s = max(dot(d, u_sun), 0.0);
    c += vec3(1.0, 0.9, 0.7) * (pow(s, 400.0) * 8.0 + pow(s, 8.0) * 0.25);
    f_colour = vec4(tonemap(c * u_exposure), 1.0);
    f_depth = uintBitsToFloat(0x7f800000u);  // +inf: sky
}
"""

_SHADOW_VERTEX = """
#version 330
uniform mat4 u_shadow_from_world;
in vec3 in_pos;
void main() { gl_Position = u_shadow_from_world * vec4(in_pos, 1.0); }
"""

_SHADOW_FRAGMENT = """
#version 330
void main() {}
"""


# Cars and trees in chunks whose nearest point is further than this are not drawn: a car there is
# ~5 x 1.6 px at 640 px and 90 deg, and small far triangles dominate a CPU rasteriser's frame time.
# Depth truth stays exactly that of what is drawn.  None draws everything.
DETAIL_DISTANCE_M = 300.0


@dataclass(frozen=True)
class Lighting:
    """Sun, sky and haze.  Colours are linear RGB radiance-like gains (the tone curve maps them to 8 bits)."""

    sun_colour: tuple[float, float, float] = (1.55, 1.45, 1.3)
    sky_colour: tuple[float, float, float] = (0.42, 0.5, 0.62)
    ground_colour: tuple[float, float, float] = (0.2, 0.19, 0.17)
    zenith_colour: tuple[float, float, float] = (0.18, 0.32, 0.62)
    haze_colour: tuple[float, float, float] = (0.62, 0.7, 0.8)
    haze_per_m: float = 1.0 / 2500.0
    shadows: bool = True
    # over the ~1.1 km city 2048 gives 0.55 m texels, softened by 2x2 PCF; 4096 costs ~10 % more per frame
    shadow_map_size: int = 2048


def _perspective(K, width: int, height: int, near: float, far: float) -> np.ndarray:
    """Clip <- optical for OpenCV intrinsics; image row v lands on framebuffer row v (no flip on read-back)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    s = K[0, 1]
    return np.array(
        [
            [2 * fx / width, 2 * s / width, (2 * cx + 1) / width - 1, 0],
            [0, 2 * fy / height, (2 * cy + 1) / height - 1, 0],
            [0, 0, (far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, 1, 0],
        ]
    )


def pose_to_T_enu_optical(pose) -> np.ndarray:
    """A 4x4 T_enu_optical from either form :meth:`Renderer.render` accepts."""
    if isinstance(pose, np.ndarray) and pose.shape == (4, 4):
        return pose.astype(np.float64)
    position_ned, q_ned_optical = pose
    T = np.eye(4)
    T[:3, :3] = R_NED_ENU @ quat_to_rotmat(q_ned_optical)  # R_enu_ned @ R_ned_optical (R_NED_ENU is its own inverse)
    T[:3, 3] = ned_to_enu(position_ned)
    return T


def _set(prog, name: str, value) -> None:
    """Set a uniform if the shader kept it (GLSL compilers drop unused ones)."""
    u = prog.get(name, None)
    if u is not None:
        u.value = value


def _write(prog, name: str, data: bytes) -> None:
    u = prog.get(name, None)
    if u is not None:
        u.write(data)


def _mat(m) -> bytes:
    return np.asarray(m, dtype=np.float32).T.tobytes()  # GLSL matrices are column-major


def create_gl_context(backend: str = "egl"):
    """A standalone moderngl context, with Triton kept out of this process from then on.

    Mesa's llvmpipe loads its own LLVM into the process; importing Triton (whose library carries another LLVM)
    after that is a segmentation fault (seen: llvmpipe's LLVM 15, Triton 3.7).  PyTorch's CUDA wheels bring Triton
    and import it lazily (``torch._dynamo``, reached by an optimiser's first step or the ONNX exporter), so a process
    that renders and then trains or exports would crash.  A ``None`` in ``sys.modules`` makes ``import triton``
    raise ImportError, which PyTorch reads as "no Triton" (it is of no use to a process rendering on the CPU).
    """
    import sys

    import moderngl

    sys.modules.setdefault("triton", None)
    return moderngl.create_context(standalone=True, backend=backend)


class Renderer:
    """Off-screen renderer of one World at one resolution.  ``render`` -> (rgb uint8 HxWx3, depth float32 HxW)."""

    def __init__(
        self,
        world: World,
        width: int,
        height: int,
        *,
        near: float = 0.5,
        far: float = 6000.0,
        lighting: Lighting | None = None,
        detail_distance_m: float | None = DETAIL_DISTANCE_M,
        backend: str = "egl",
    ):
        import moderngl

        if width < 1 or height < 1:
            raise ValueError(f"render size {width}x{height} must be positive")
        self.world, self.width, self.height = world, int(width), int(height)
        self.near, self.far = float(near), float(far)
        self.detail_distance_m = detail_distance_m
        self.lighting = lighting or Lighting()
        try:
            self.ctx = create_gl_context(backend)
        except Exception as err:  # no EGL library, no driver, no device
            from flights.common.errors import UserError

            raise UserError(
                f"the sim camera needs an OpenGL context through {backend.upper()} and could not get one ({err}); "
                "install Mesa's EGL (apt-get install libegl1 libgl1-mesa-dri) and see `uavdepth doctor`"
            ) from None
        ctx = self.ctx
        self._prog = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._vbo = ctx.buffer(np.ascontiguousarray(world.vertices, dtype=np.float32))
        self._ibo = ctx.buffer(np.ascontiguousarray(world.indices, dtype=np.uint32))
        self._vao = ctx.vertex_array(
            self._prog,
            [(self._vbo, "3f 3f 2f 1f 3f", "in_pos", "in_nrm", "in_uv", "in_layer", "in_tint")],
            self._ibo,
            index_element_size=4,
        )
        tex = np.ascontiguousarray(world.textures)
        n_layers, size = tex.shape[0], tex.shape[1]
        self._tex = ctx.texture_array((size, size, n_layers), 3, tex.tobytes(), alignment=1)
        self._tex.build_mipmaps()
        self._tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._tex.repeat_x = self._tex.repeat_y = True
        # no anisotropic filtering: on llvmpipe it costs 4-5x the frame time
        self._sky = ctx.program(vertex_shader=_SKY_VERTEX, fragment_shader=_SKY_FRAGMENT)
        tri = np.array([-1, -1, 3, -1, -1, 3], dtype=np.float32)
        self._sky_vbo = ctx.buffer(tri.tobytes())
        self._sky_vao = ctx.vertex_array(self._sky, [(self._sky_vbo, "2f", "in_xy")])
        self._colour_rb = ctx.renderbuffer((self.width, self.height), 4)
        self._depth_rb = ctx.renderbuffer((self.width, self.height), 1, dtype="f4")
        self._zbuf = ctx.depth_renderbuffer((self.width, self.height))
        self._fbo = ctx.framebuffer([self._colour_rb, self._depth_rb], self._zbuf)
        self._sun = np.asarray(world.sun_direction, dtype=np.float64)
        self._sun /= np.linalg.norm(self._sun)
        self._shadow_from_world = np.eye(4)
        self._shadow_tex = None
        if self.lighting.shadows:
            self._make_shadow_map()
        else:  # a 1x1 map keeps the sampler bound; u_shadows=0 skips it
            self._shadow_tex = ctx.depth_texture((1, 1))
        self._shadow_tex.compare_func = "<="
        self._shadow_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._tex.use(0)
        self._shadow_tex.use(1)
        self._set_static_uniforms()

    # -- setup ----------------------------------------------------------------

    def _make_shadow_map(self) -> None:
        """Render the world's depth once from the sun (orthographic over the city's extent)."""
        ctx, w = self.ctx, self.world
        lo, hi = w.bounds()
        # cover the city (where shadows matter), not the farmland out to the horizon
        half = 0.5 * (w.size_m if w.size_m else float(np.max(hi[:2] - lo[:2]))) + 60.0
        centre = np.array([0.0, 0.0, 0.0]) if w.size_m else (lo + hi) / 2
        zmax = float(hi[2]) + 5
        fwd = -self._sun  # light travels along -sun
        up = np.array([0.0, 1.0, 0.0]) if abs(fwd[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        eye = centre - fwd * (zmax / max(-fwd[2], 0.2) + 10)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = right, up, -fwd
        view[:3, 3] = -view[:3, :3] @ eye
        # extent: project the city's box corners
        corners = np.array(
            [[x, y, z] for x in (-half, half) for y in (-half, half) for z in (lo[2], zmax)]
        ) + centre * [1, 1, 0]
        pc = corners @ view[:3, :3].T + view[:3, 3]
        mn, mx = pc.min(0), pc.max(0)
        # orthographic: x, y over the city's footprint; the nearest point to the sun (largest view z) -> -1
        ortho = np.eye(4)
        ortho[0, 0], ortho[0, 3] = 2 / (mx[0] - mn[0]), -(mx[0] + mn[0]) / (mx[0] - mn[0])
        ortho[1, 1], ortho[1, 3] = 2 / (mx[1] - mn[1]), -(mx[1] + mn[1]) / (mx[1] - mn[1])
        ortho[2, 2], ortho[2, 3] = -2 / (mx[2] - mn[2]), (mx[2] + mn[2]) / (mx[2] - mn[2])
        self._shadow_from_world = ortho @ view
        size = self.lighting.shadow_map_size
        self._shadow_tex = ctx.depth_texture((size, size))
        fbo = ctx.framebuffer(depth_attachment=self._shadow_tex)
        prog = ctx.program(vertex_shader=_SHADOW_VERTEX, fragment_shader=_SHADOW_FRAGMENT)
        _write(prog, "u_shadow_from_world", _mat(self._shadow_from_world))
        vao = ctx.vertex_array(prog, [(self._vbo, "3f 36x", "in_pos")], self._ibo, index_element_size=4)
        fbo.use()
        fbo.clear(depth=1.0)
        ctx.enable(self.ctx.DEPTH_TEST)
        ctx.disable(self.ctx.CULL_FACE)
        vao.render()
        ctx.finish()
        vao.release()
        prog.release()
        fbo.release()

    def _set_static_uniforms(self) -> None:
        L = self.lighting
        p = self._prog
        _set(p, "u_tex", 0)
        _set(p, "u_shadow_map", 1)
        _set(p, "u_sun", tuple(self._sun))  # (vertex shader)
        _set(p, "u_sun_colour", L.sun_colour)
        _set(p, "u_sky_colour", L.sky_colour)
        _set(p, "u_ground_colour", L.ground_colour)
        _set(p, "u_haze_colour", L.haze_colour)
        _set(p, "u_haze", L.haze_per_m)
        _set(p, "u_shadows", 1.0 if L.shadows else 0.0)
        _write(p, "u_shadow_from_world", _mat(self._shadow_from_world))
        s = self._sky
        _set(s, "u_sun", tuple(self._sun))
        _set(s, "u_zenith_colour", L.zenith_colour)
        _set(s, "u_haze_colour", L.haze_colour)

    # -- rendering ------------------------------------------------------------

    def _visible_ranges(self, clip_from_world: np.ndarray, eye: np.ndarray) -> list[tuple[int, int]]:
        """(first, count) index ranges of the chunks whose boxes may be in view, nearest first.

        Drawing near chunks first lets the depth test reject hidden fragments before shading them.
        """
        b = self.world.chunk_bounds.astype(np.float64)
        idx = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        corners = np.stack([b[:, idx[:, 0], 0], b[:, idx[:, 1], 1], b[:, idx[:, 2], 2], np.ones((len(b), 8))], axis=-1)
        c = corners @ clip_from_world.T  # (C, 8, 4)
        x, y, z, w = c[..., 0], c[..., 1], c[..., 2], c[..., 3]
        out = (
            np.all(x < -w, 1)
            | np.all(x > w, 1)
            | np.all(y < -w, 1)
            | np.all(y > w, 1)
            | np.all(z < -w, 1)
            | np.all(z > w, 1)
        )
        nearest = np.clip(eye, b[:, 0], b[:, 1])
        dist = np.linalg.norm(nearest - eye, axis=1)
        out |= self.world.far_detail_chunks(eye, self.detail_distance_m)
        visible = np.flatnonzero(~out)
        visible = visible[np.argsort(dist[visible], kind="stable")]
        return [(int(self.world.chunks[i, 0]), int(self.world.chunks[i, 1])) for i in visible]

    def render(self, K, pose, *, exposure: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Render one view: (rgb HxWx3 uint8, depth HxW float32 metres along the optical axis, inf for sky)."""
        import moderngl

        K = np.asarray(K, dtype=np.float64)
        T = pose_to_T_enu_optical(pose)
        R, t = T[:3, :3], T[:3, 3]
        view = np.eye(4)
        view[:3, :3] = R.T
        view[:3, 3] = -R.T @ t
        clip_from_world = _perspective(K, self.width, self.height, self.near, self.far) @ view
        ctx, p = self.ctx, self._prog
        self._fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        self._fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<="
        ctx.front_face = "cw"  # the y-flip in the projection mirrors the winding
        if self.world.cull_backfaces:
            ctx.enable(moderngl.CULL_FACE)
        else:
            ctx.disable(moderngl.CULL_FACE)
        _write(p, "u_clip_from_world", _mat(clip_from_world))
        _set(p, "u_k", (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        _set(p, "u_cam", tuple(t))
        _set(p, "u_exposure", float(exposure))
        for first, count in self._visible_ranges(clip_from_world, t):
            self._vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        s = self._sky
        _write(s, "u_world_from_optical", _mat(R))
        _set(s, "u_k", (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        _set(s, "u_exposure", float(exposure))
        ctx.disable(moderngl.CULL_FACE)
        ctx.depth_mask = False
        self._sky_vao.render(moderngl.TRIANGLES)
        ctx.depth_mask = True
        rgb = np.frombuffer(self._fbo.read(components=3, attachment=0, alignment=1), np.uint8)
        depth = np.frombuffer(self._fbo.read(components=1, attachment=1, dtype="f4", alignment=1), np.float32)
        return rgb.reshape(self.height, self.width, 3), depth.reshape(self.height, self.width)

    def close(self) -> None:
        if self.ctx is not None:
            self.ctx.release()
            self.ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
