"""Panda3D offscreen renderer (the only module that imports panda3d): the scene, the cameras and readback.

Headless GL through EGL (`p3headlessgl`, Mesa llvmpipe on CPU servers). One buffer holds the requested cameras
stacked vertically, so a frame is one render and one readback. Lighting, night headlights, wet roads, snow
cover and depth-dependent exponential fog are computed by one small `#version 130` GLSL shader
(`setShaderAuto` fails on this Mesa); rain and snow particles are drawn afterwards in NumPy (see effects).
"""

from __future__ import annotations

import math
import os
from functools import lru_cache
from typing import Any

import numpy as np

from selforacle.errors import SelfOracleError
from selforacle.sim.conditions import Appearance, Environment
from selforacle.sim.effects import apply_weather
from selforacle.sim.meshes import Mesh, road_meshes, terrain_tiles, water_mesh
from selforacle.sim.props import barrier_mesh, props_mesh, sky_dome
from selforacle.sim.scenery import get_scenery
from selforacle.sim.tracks import get_track, track_spec

PRC = """
load-display p3headlessgl
window-type none
sync-video false
audio-library-name null
framebuffer-multisample 0
notify-level error
default-directnotify-level error
cull-bin opaque 20 front_to_back
"""
#: Camera height above the road [m], forward offset from the car's centre [m], side offset of left/right [m].
CAMERA_HEIGHT, CAMERA_FORWARD, CAMERA_SIDE = 1.9, 0.8, 1.0
#: Downward tilt of the cameras [deg]; horizontal and vertical field of view [deg].
CAMERA_TILT, FOV_H, FOV_V = -9.0, 75.0, 41.0
TILE = 96.0
#: Mesa llvmpipe's rasteriser threads. 0 rasterises in the calling thread: the pixels are the same, and one
#: process's frame costs 3.5 ms of CPU instead of 5.5 ms with a thread per core (benchmarks/results-profile.md);
#: a study already keeps every core busy with one worker each. The environment variable overrides it.
LLVMPIPE_THREADS = "0"
PALETTES: dict[str, dict[str, tuple[float, float, float]]] = {
    "lake": {"asphalt": (0.34, 0.34, 0.35), "shoulder": (0.62, 0.56, 0.44), "grass": (0.38, 0.56, 0.22),
             "ground2": (0.5, 0.45, 0.35), "sand": (0.82, 0.75, 0.56)},
    "jungle": {"asphalt": (0.29, 0.29, 0.31), "shoulder": (0.45, 0.36, 0.24), "grass": (0.16, 0.38, 0.11),
               "ground2": (0.32, 0.26, 0.15), "sand": (0.8, 0.72, 0.5)},
    "mountain": {"asphalt": (0.31, 0.31, 0.32), "shoulder": (0.56, 0.5, 0.42), "grass": (0.42, 0.46, 0.26),
                 "ground2": (0.55, 0.46, 0.37), "sand": (0.8, 0.72, 0.5)},
}

VERTEX = """#version 130
uniform mat4 p3d_ModelViewProjectionMatrix;
uniform mat4 p3d_ModelMatrix;
uniform vec3 u_ambient; uniform vec3 u_sun; uniform vec3 u_sundir; uniform vec3 u_campos;
uniform vec3 u_zenith; uniform vec3 u_horizon; uniform vec3 u_fogcol; uniform vec4 u_fx;
in vec4 p3d_Vertex; in vec3 p3d_Normal; in vec4 p3d_Color; in vec2 p3d_MultiTexCoord0;
out vec3 v_world; out vec3 v_normal; out vec3 v_albedo; out vec3 v_lit; out float v_fog; out float v_dist;
void main() {
  gl_Position = p3d_ModelViewProjectionMatrix * p3d_Vertex;
  v_world = (p3d_ModelMatrix * p3d_Vertex).xyz;
  int mat = int(p3d_MultiTexCoord0.x + 0.5);
  vec3 n = p3d_Normal; v_normal = n;
  if (mat == 4) {  // sky: gradient, fogged as seen from far away; no lighting
    vec3 d = normalize(v_world - u_campos);
    vec3 sky = mix(u_horizon, u_zenith, sqrt(clamp(d.z, 0.0, 1.0)));
    v_lit = mix(u_fogcol, sky, exp(-u_fx.x * 250.0)); v_albedo = vec3(0.0); v_fog = 0.0; v_dist = 0.0; return;
  }
  vec3 albedo = p3d_Color.rgb; float wet = u_fx.y;
  albedo *= mat == 1 ? 1.0 - 0.5 * wet : (mat == 2 ? 1.0 - 0.3 * wet : (mat == 3 ? 1.0 : 1.0 - 0.25 * wet));
  float cover = mat == 1 ? 0.62 : (mat == 2 ? 0.8 : (mat == 3 ? 0.0 : pow(abs(n.z), 0.6)));
  albedo = mix(albedo, vec3(0.92, 0.93, 0.96), u_fx.z * cover);
  vec3 lit = albedo * (u_ambient + u_sun * abs(dot(n, u_sundir)));
  if (mat == 3) lit = mix(lit, u_horizon * 0.7, 0.3);
  if (mat == 1) lit += wet * 0.12 * u_horizon;
  v_albedo = albedo; v_lit = lit; v_fog = 1.0;
  v_dist = length(v_world - u_campos);  // interpolated distance: fog stays exponential per fragment
}
"""
#: Fragment program without headlights: lighting was computed per vertex (about twice as fast on llvmpipe).
FRAGMENT_DAY = """#version 130
in vec3 v_lit; in float v_dist; uniform vec3 u_fogcol; uniform vec4 u_fx; out vec4 o_colour;
void main() { o_colour = vec4(mix(u_fogcol, v_lit, exp(-u_fx.x * v_dist)), 1.0); }
"""
#: Fragment program with headlights: a per-fragment spot cone, and per-fragment fog.
FRAGMENT = """#version 130
in vec3 v_world; in vec3 v_normal; in vec3 v_albedo; in vec3 v_lit; in float v_fog; in float v_dist;
uniform vec3 u_campos; uniform vec3 u_lightpos; uniform vec3 u_fwd; uniform vec3 u_fogcol; uniform vec4 u_fx;
out vec4 o_colour;
void main() {
  vec3 colour = v_lit;
  {  // headlights: a spot cone from the car, falling off with distance
    vec3 l = v_world - u_lightpos; float ld2 = dot(l, l); float inv = inversesqrt(ld2);
    float cone = smoothstep(0.86, 0.97, dot(l, u_fwd) * inv);
    float lambert = 0.3 + 0.7 * abs(dot(v_normal, l)) * inv;
    colour += v_albedo * (u_fx.w * cone * lambert * 260.0 / (ld2 + 40.0)) * vec3(1.0, 0.95, 0.82);
  }
  o_colour = vec4(mix(u_fogcol, colour, exp(-u_fx.x * v_dist * v_fog)), 1.0);
}
"""


def _split_tiles(mesh: Mesh, size: float = TILE) -> list[Mesh]:
    """Cut a mesh into pieces by the tile of each triangle's centroid, so the camera can cull them."""
    if not len(mesh.triangles):
        return []
    centre = mesh.vertices[mesh.triangles][:, :, :2].mean(axis=1)
    key = np.floor(centre / size).astype(np.int64)
    key = key[:, 0] * 100003 + key[:, 1]
    out = []
    for k in np.unique(key):
        tris = mesh.triangles[key == k]
        used, inverse = np.unique(tris, return_inverse=True)
        out.append(Mesh(mesh.vertices[used], inverse.reshape(-1, 3).astype(np.uint32)))
    return out


@lru_cache(maxsize=1)
def _panda() -> tuple[Any, Any, Any]:
    """(panda3d.core, the headless pipe, the graphics engine), configured once per process."""
    os.environ.setdefault("LP_NUM_THREADS", LLVMPIPE_THREADS)  # read by Mesa when the GL pipe opens
    try:
        import panda3d.core as p3d
    except ImportError as exc:  # pragma: no cover
        raise SelfOracleError(f"rendering needs panda3d ({exc}); use render=False for geometry only") from exc
    p3d.loadPrcFileData("selforacle-sim", PRC)
    pipe = p3d.GraphicsPipeSelection.get_global_ptr().make_default_pipe()
    if pipe is None:
        raise SelfOracleError("Panda3D found no graphics pipe (p3headlessgl/EGL); use render=False")
    return p3d, pipe, p3d.GraphicsEngine.get_global_ptr()


def _vertex_format(p3d: Any) -> Any:
    """Interleaved float32 format: position 3, normal 3, colour 4, texcoord 2 (the layout of Mesh.vertices)."""
    arr = p3d.GeomVertexArrayFormat()
    arr.add_column(p3d.InternalName.get_vertex(), 3, p3d.Geom.NT_float32, p3d.Geom.C_point)
    arr.add_column(p3d.InternalName.get_normal(), 3, p3d.Geom.NT_float32, p3d.Geom.C_normal)
    arr.add_column(p3d.InternalName.get_color(), 4, p3d.Geom.NT_float32, p3d.Geom.C_color)
    arr.add_column(p3d.InternalName.get_texcoord(), 2, p3d.Geom.NT_float32, p3d.Geom.C_texcoord)
    return p3d.GeomVertexFormat.register_format(p3d.GeomVertexFormat(arr))


def _geom_node(p3d: Any, fmt: Any, mesh: Mesh, name: str) -> Any:
    """A GeomNode whose vertex and index arrays are filled straight from the NumPy buffers."""
    vdata = p3d.GeomVertexData(name, fmt, p3d.Geom.UH_static)
    vdata.unclean_set_num_rows(len(mesh.vertices))
    memoryview(vdata.modify_array(0)).cast("B")[:] = np.ascontiguousarray(mesh.vertices, np.float32).tobytes()
    tris = p3d.GeomTriangles(p3d.Geom.UH_static)
    tris.set_index_type(p3d.Geom.NT_uint32)
    handle = tris.modify_vertices()
    handle.unclean_set_num_rows(mesh.triangles.size)
    memoryview(handle).cast("B")[:] = np.ascontiguousarray(mesh.triangles, np.uint32).tobytes()
    geom = p3d.Geom(vdata)
    geom.add_primitive(tris)
    node = p3d.GeomNode(name)
    node.add_geom(geom)
    return node


@lru_cache(maxsize=3)
def _scene(track_name: str) -> tuple[Any, Any, tuple[Any, Any]]:
    """(root NodePath, sky NodePath, (day shader, night shader)) of a track, built once per process."""
    p3d, _, _ = _panda()
    fmt = _vertex_format(p3d)
    track = get_track(track_name)
    scenery = get_scenery(track_name)
    spec = track_spec(track_name)
    rng = np.random.default_rng(spec.look_seed)
    palette = PALETTES[spec.theme]
    root = p3d.NodePath(f"scene-{track_name}")
    pieces = terrain_tiles(scenery, palette, rng)
    pieces += _split_tiles(Mesh.concat([water_mesh(scenery)]), 1e6)
    for i, mesh in enumerate(pieces):
        root.attach_new_node(_geom_node(p3d, fmt, mesh, f"terrain{i}"))
    for i, mesh in enumerate(_split_tiles(road_meshes(track, palette, rng))):
        np_ = root.attach_new_node(_geom_node(p3d, fmt, mesh, f"road{i}"))
        np_.set_depth_offset(1)
    for i, mesh in enumerate(_split_tiles(props_mesh(scenery.props, track))):
        root.attach_new_node(_geom_node(p3d, fmt, mesh, f"props{i}"))  # closed, outward-wound: back faces culled
    for i, mesh in enumerate(_split_tiles(barrier_mesh(scenery))):
        root.attach_new_node(_geom_node(p3d, fmt, mesh, f"rail{i}")).set_two_sided(True)
    sky = root.attach_new_node(_geom_node(p3d, fmt, sky_dome(), "sky"))
    sky.set_two_sided(True)
    sky.set_bin("fixed", 0)  # drawn last: hidden sky pixels fail the depth test instead of being shaded
    sky.set_depth_write(False)
    sky.node().set_bounds(p3d.OmniBoundingVolume())
    sky.node().set_final(True)
    shaders = (p3d.Shader.make(p3d.Shader.SL_GLSL, VERTEX, FRAGMENT_DAY),
               p3d.Shader.make(p3d.Shader.SL_GLSL, VERTEX, FRAGMENT))
    root.set_shader(shaders[0])
    return root, sky, shaders


class Renderer:
    """Render 160x320 RGB frames of `cameras` ('center', 'left', 'right') on one track's scene."""

    def __init__(self, track: str, cameras: tuple[str, ...] = ("center",), *, seed: int = 0,
                 height: int = 160, width: int = 320) -> None:
        p3d, pipe, engine = _panda()
        self._p3d, self._engine = p3d, engine
        self.cameras, self.seed, self.height, self.width = tuple(cameras), abs(int(seed)), height, width
        self.root, self.sky, self._shaders = _scene(track)
        fbp = p3d.FrameBufferProperties()
        fbp.set_rgb_color(True)
        fbp.set_rgba_bits(8, 8, 8, 0)
        fbp.set_depth_bits(24)
        props = p3d.WindowProperties.size(width, height * len(self.cameras))
        self.buffer = engine.make_output(pipe, f"sim-{id(self)}", 0, fbp, props, p3d.GraphicsPipe.BF_refuse_window)
        if self.buffer is None:
            raise SelfOracleError("Panda3D could not open an offscreen buffer (p3headlessgl); use render=False")
        self.texture = p3d.Texture()
        self.buffer.add_render_texture(self.texture, p3d.GraphicsOutput.RTM_copy_ram)
        self.rig = self.root.attach_new_node(f"rig-{id(self)}")
        n = len(self.cameras)
        self.regions = []
        side = {"center": 0.0, "left": -CAMERA_SIDE, "right": CAMERA_SIDE}
        for k, name in enumerate(self.cameras):
            cam = p3d.Camera(f"cam-{name}")
            lens = p3d.PerspectiveLens()
            lens.set_fov(FOV_H, FOV_V)
            lens.set_near_far(0.3, 340.0)
            cam.set_lens(lens)
            cnp = self.rig.attach_new_node(cam)
            cnp.set_pos(side[name], CAMERA_FORWARD, CAMERA_HEIGHT)
            cnp.set_p(CAMERA_TILT)
            region = self.buffer.make_display_region(0, 1, 1 - (k + 1) / n, 1 - k / n)
            region.set_camera(cnp)
            region.set_clear_color_active(True)
            region.set_clear_depth_active(True)
            self.regions.append(region)
        self.buffer.set_active(False)

    def render(self, x: float, y: float, z: float, yaw: float, pitch: float, look: Appearance,
               env: Environment, frame: int) -> dict[str, np.ndarray]:
        """Render all cameras for a car at (x, y, z) heading `yaw` [rad] pitched by `pitch` [rad]."""
        p3d = self._p3d
        self.rig.set_pos(x, y, z)
        self.rig.set_hpr(math.degrees(yaw) - 90.0, math.degrees(pitch), 0.0)
        cam_pos = p3d.Point3(x + CAMERA_FORWARD * math.cos(yaw), y + CAMERA_FORWARD * math.sin(yaw), z + CAMERA_HEIGHT)
        self.sky.set_pos(cam_pos)
        el = math.radians(8.0 + 62.0 * max(look.sun_elevation, 0.0))
        sundir = p3d.Vec3(math.cos(el) * 0.6, math.cos(el) * 0.8, math.sin(el))
        r = self.root
        r.set_shader(self._shaders[1 if look.headlights > 0.0 else 0])
        r.set_shader_input("u_ambient", p3d.Vec3(*look.ambient))
        r.set_shader_input("u_sun", p3d.Vec3(*look.sun))
        r.set_shader_input("u_sundir", sundir)
        r.set_shader_input("u_campos", cam_pos)
        r.set_shader_input("u_lightpos", p3d.Point3(x, y, z + 0.8))
        r.set_shader_input("u_fwd", p3d.Vec3(math.cos(yaw), math.sin(yaw), -0.06).normalized())
        r.set_shader_input("u_zenith", p3d.Vec3(*look.sky_zenith))
        r.set_shader_input("u_horizon", p3d.Vec3(*look.sky_horizon))
        r.set_shader_input("u_fogcol", p3d.Vec3(*look.fog_colour))
        r.set_shader_input("u_fx", p3d.Vec4(look.fog_density, look.wetness, look.snow_cover, look.headlights))
        for region in self.regions:
            region.set_clear_color(p3d.LColor(*look.fog_colour, 1.0))
        self.buffer.set_active(True)
        self._engine.render_frame()
        self.buffer.set_active(False)
        raw = np.frombuffer(self.texture.get_ram_image_as("RGB"), np.uint8)
        img = raw.reshape(self.texture.get_y_size(), self.texture.get_x_size(), 3)[::-1]
        frames = {}
        for k, name in enumerate(self.cameras):
            part = np.ascontiguousarray(img[k * self.height:(k + 1) * self.height])
            frames[name] = apply_weather(part, env, look, self.seed, frame, k)
        return frames

    def close(self) -> None:
        """Remove the offscreen buffer and the camera rig, and release the render and transform states the run
        left unused (`release_states`)."""
        if self.buffer is not None:
            self._engine.remove_window(self.buffer)
            self.buffer = None
            self.rig.remove_node()
            release_states(self._p3d)


def release_states(p3d: Any) -> int:
    """Free Panda3D's interned render and transform states that nothing holds any more; returns how many.

    Each frame's camera pose and shader inputs make new states, which Panda3D keeps in its caches: without this a
    worker process grows by some 80 MB with each run it renders on a pose or weather it had not rendered before
    (benchmarks/results-worker-memory.md). The pixels do not change."""
    freed = 0
    for cls in (p3d.RenderState, p3d.TransformState):
        cls.clear_cache()  # drop the composition caches, which hold on to the states they composed
        while (n := cls.garbage_collect()) > 0:
            freed += n
    return freed
