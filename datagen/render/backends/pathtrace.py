"""The path-traced back end: Mitsuba 3 with soft shadows, area lights and interreflections.

One `aov` integrator pass yields colour with coverage alpha (a `path` integrator with emitters
hidden, so the background is black and transparent), world positions and shading normals;
depth and camera-frame normals are derived from the last two. Every pixel averages its samples
with a box filter, so edge pixels hold coverage-weighted means, as in the rasterizer.

One scene is built per mesh and image size, with a fixed rig: both sensors, an environment map
and MAX_LIGHTS slots of each light kind. A view only updates parameters (unused slots get
sampling weight 0), because Mitsuba bakes construction-time values into its JIT kernels:
rebuilding the scene per view recompiles them every time (~0.3 s each), while updated
parameters reuse them.

Variant: `llvm_ad_rgb` when Dr.Jit finds LLVM 19 or newer (older LLVM aborts the process on
an unsupported `fminimum` instruction), else `scalar_rgb`.
"""

from __future__ import annotations

from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np

from datagen.geometry.cameras import Camera
from datagen.render.backends.base import (
    RenderedView,
    RenderMesh,
    RenderSettings,
    face_camera,
    single_threaded_blas,
)
from datagen.render.lights import LIGHT_KINDS, MAX_LIGHTS, Environment, Light
from datagen.render.materials import linear_to_srgb, srgb_to_linear
from schemas.conventions import unit_sphere

MIN_LLVM_MAJOR = 19
# Our camera axes (x right, y down, z forward) to Mitsuba's (x left, y up, z forward).
CV_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])
# Resolution of the latitude-longitude map the environment is baked into: order-2 SH has no
# detail finer than a few tens of degrees.
ENVMAP_SIZE = (32, 64)
# Corners of a unit square in its own (u, v) axes, counter-clockwise about its normal.
QUAD_CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
QUAD_FACES = np.array([0, 1, 2, 0, 2, 3], dtype=np.uint32)
# Scenes live in the mesh's unit frame (bounding radius 1): fixed clip planes suit every
# sampled camera, and two specks at +-ANCHOR fix the scene bounds.
NEAR_CLIP, FAR_CLIP, ANCHOR = 1e-3, 1e4, 1e3


def select_variant() -> str:
    """The fastest Mitsuba variant that works here."""
    llvm = dr.has_backend(dr.JitBackend.LLVM) and dr.detail.llvm_version()[0] >= MIN_LLVM_MAJOR
    return "llvm_ad_rgb" if llvm and "llvm_ad_rgb" in mi.variants() else "scalar_rgb"


def _transform(matrix: np.ndarray) -> mi.ScalarTransform4f:
    return mi.ScalarTransform4f([[float(x) for x in row] for row in matrix])


def _floats(values: np.ndarray) -> list[float]:
    return [float(x) for x in values]


def _rgb(value: np.ndarray) -> dict:
    return {"type": "rgb", "value": _floats(value)}


def _reflectance(mesh: RenderMesh) -> dict:
    """The albedo in linear RGB: a bitmap over UVs, or the shape's per-vertex attribute."""
    if mesh.material.texture is None:
        return {"type": "mesh_attribute", "name": "vertex_color"}
    linear = srgb_to_linear(mesh.material.texture / 255.0).astype(np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(linear), "raw": True, "filter_type": "bilinear"}


def _shape(mesh: RenderMesh) -> mi.Mesh:
    """A Mitsuba mesh with smooth normals and a two-sided diffuse BSDF (open surfaces show both
    sides, as in the rasterizer)."""
    textured = mesh.material.texture is not None
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "twosided",
                                  "bsdf": {"type": "diffuse", "reflectance": _reflectance(mesh)}})
    shape = mi.Mesh("mesh", len(mesh.vertices), len(mesh.faces), props=props,
                    has_vertex_normals=True, has_vertex_texcoords=textured)
    params = mi.traverse(shape)
    params["vertex_positions"] = mesh.vertices.astype(np.float32).ravel()
    params["faces"] = mesh.faces.astype(np.uint32).ravel()
    params["vertex_normals"] = mesh.normals.astype(np.float32).ravel()
    if textured:
        # Mitsuba reads texture rows top-down (v = 0 at the top), trimesh bottom-up.
        uv = mesh.material.uv.astype(np.float32) * [1.0, -1.0] + [0.0, 1.0]
        params["vertex_texcoords"] = uv.ravel()
    params.update()
    if not textured:
        colours = srgb_to_linear(mesh.material.vertex_colors).astype(np.float32)
        shape.add_attribute("vertex_color", 3, colours.ravel())
    return shape


def _black() -> dict:
    return {"type": "diffuse", "reflectance": _rgb(np.zeros(3))}


def _quad(name: str) -> mi.Mesh:
    """An area-light slot: a two-triangle square that emits along its normal, reflects nothing,
    and is positioned per view through its vertex buffer."""
    props = mi.Properties()
    props["emitter"] = mi.load_dict({"type": "area", "radiance": _rgb(np.zeros(3))})
    props["bsdf"] = mi.load_dict(_black())
    quad = mi.Mesh(name, 4, 2, props=props)
    params = mi.traverse(quad)
    params["faces"] = QUAD_FACES
    params.update()
    return quad


def quad_corners(center: np.ndarray, u: np.ndarray, v: np.ndarray, half: float) -> np.ndarray:
    """The four corners (4, 3) of a square of half-side `half` about `center`."""
    return center + half * (QUAD_CORNERS[:, :1] * u + QUAD_CORNERS[:, 1:] * v)


# Unused area slots: a speck far below the object, never sampled and never in view.
PARKED = quad_corners(np.array([0.0, 0.0, -0.5 * ANCHOR]), np.eye(3)[0], np.eye(3)[1], 1e-6)


def _film(size: tuple[int, int]) -> dict:
    return {"type": "hdrfilm", "width": size[0], "height": size[1], "pixel_format": "rgba",
            "rfilter": {"type": "box"}}


def envmap_directions(height: int, width: int) -> np.ndarray:
    """World directions (height, width, 3) at the pixel centres of a Mitsuba latitude-longitude
    map with the identity transform: u = atan2(x, -z) / 2pi, v = acos(y) / pi."""
    phi = 2.0 * np.pi * (np.arange(width) + 0.5) / width
    theta = np.pi * (np.arange(height) + 0.5) / height
    sin_theta = np.sin(theta)[:, None]
    return np.stack([np.sin(phi)[None] * sin_theta,
                     np.broadcast_to(np.cos(theta)[:, None], (height, width)),
                     -np.cos(phi)[None] * sin_theta], axis=-1)


def envmap_radiance(environment: Environment) -> np.ndarray:
    """The environment's radiance baked into a (height, width, 3) latitude-longitude map."""
    directions = envmap_directions(*ENVMAP_SIZE).reshape(-1, 3)
    radiance = np.clip(environment.radiance(directions), 0.0, None)
    return radiance.reshape(*ENVMAP_SIZE, 3).astype(np.float32)


class PathTraceBackend:
    """Mitsuba 3 path tracing of a diffuse mesh."""

    name = "mitsuba"

    def __init__(self, settings: RenderSettings) -> None:
        self.settings = settings
        self.variant = select_variant()
        mi.set_variant(self.variant)
        self.mesh: RenderMesh | None = None
        self.center, self.radius = np.zeros(3), 1.0
        self.scene: mi.Scene | None = None
        self.size: tuple[int, int] | None = None
        self.params: mi.SceneParameters | None = None
        self.sensors: dict[str, mi.Sensor] = {}
        self.quads: dict[str, np.ndarray] = {}

    def describe(self) -> str:
        return (f"mitsuba {mi.__version__} {self.variant}, path tracing, {self.settings.spp} spp, "
                f"max depth {self.settings.max_depth}")

    def load(self, mesh: RenderMesh) -> None:
        """Take a mesh; it is rendered in its unit frame (centre 0, bounding radius 1), so every
        scene has the same bounds and clip planes, which Mitsuba bakes into its kernels."""
        self.center, self.radius = unit_sphere(mesh.vertices)
        self.mesh = replace(mesh, vertices=(mesh.vertices - self.center) / self.radius)
        self.scene = None

    def _unit(self, points: np.ndarray) -> np.ndarray:
        return (points - self.center) / self.radius

    def _build(self, size: tuple[int, int]) -> None:
        """The mesh's scene with the fixed rig; lights and cameras are set per view."""
        sampler = {"type": "multijitter", "sample_count": self.settings.spp}
        sensor = {"sampler": sampler, "film": _film(size), "near_clip": NEAR_CLIP,
                  "far_clip": FAR_CLIP}
        integrator = {"type": "aov", "aovs": "pp:position,nn:sh_normal",
                      "integrator": {"type": "path", "max_depth": self.settings.max_depth,
                                     "hide_emitters": True}}
        scene = {"type": "scene", "integrator": integrator, "mesh": _shape(self.mesh),
                 "environment": {"type": "envmap",
                                 "bitmap": mi.Bitmap(np.ones((*ENVMAP_SIZE, 3), np.float32))},
                 "perspective": {"type": "perspective", **sensor},
                 "orthographic": {"type": "orthographic", **sensor}}
        # Two black specks pin the scene's bounding box, whatever the mesh and lights.
        for index, corner in enumerate((-ANCHOR, ANCHOR)):
            scene[f"anchor{index}"] = {"type": "sphere", "center": [corner] * 3,
                                       "radius": 1e-6, "bsdf": _black()}
        for slot in range(MAX_LIGHTS):
            scene[f"directional{slot}"] = {"type": "directional", "irradiance": _rgb(np.zeros(3))}
            scene[f"point{slot}"] = {"type": "point", "intensity": _rgb(np.zeros(3))}
            scene[f"area{slot}"] = _quad(f"area{slot}")
        self.scene, self.size = mi.load_dict(scene), size
        self.params = mi.traverse(self.scene)
        self.sensors = {sensor.id(): sensor for sensor in self.scene.sensors()}
        self.quads = {}

    def _set_camera(self, camera: Camera) -> mi.Sensor:
        key = camera.projection
        to_world = camera.camera_to_world @ CV_TO_MITSUBA
        to_world[:3, 3] = self._unit(camera.eye)
        if key == "perspective":
            fov = 2.0 * np.degrees(np.arctan(camera.width / 2.0 / camera.K[0, 0]))
            self.params["perspective.x_fov"] = float(fov)
        else:
            to_world = to_world @ np.diag([camera.width / 2.0 / camera.K[0, 0] / self.radius,
                                           camera.height / 2.0 / camera.K[1, 1] / self.radius,
                                           1.0, 1.0])
        self.params[f"{key}.to_world"] = _transform(to_world)
        return self.sensors[key]

    def _set_area(self, slot: str, corners: np.ndarray) -> None:
        """Move an area slot only when it changes: a moved shape rebuilds the BVH."""
        previous = self.quads.get(slot)
        if previous is None or not np.array_equal(previous, corners):
            self.params[f"{slot}.vertex_positions"] = corners.astype(np.float32).ravel()
            self.quads[slot] = corners

    def _set_light(self, kind: str, slot: str, light: Light | None) -> None:
        """One light slot in the unit frame (radiant intensity scales with distance squared;
        irradiance and radiance do not); an empty slot is never sampled and emits nothing."""
        self.params[f"{slot}.emitter.sampling_weight" if kind == "area"
                    else f"{slot}.sampling_weight"] = 1.0 if light else 0.0
        colour = light.intensity * light.colour if light else np.zeros(3)
        if kind == "directional":
            self.params[f"{slot}.irradiance.value"] = _floats(colour)
            if light:
                frame = np.eye(4)
                frame[:3, 0], frame[:3, 1] = light.frame()
                frame[:3, 2] = light.direction
                self.params[f"{slot}.to_world"] = _transform(frame)
        elif kind == "point":
            self.params[f"{slot}.intensity.value"] = _floats(colour / self.radius**2)
            if light:
                self.params[f"{slot}.position"] = _floats(self._unit(light.position))
        else:
            self.params[f"{slot}.emitter.radiance.value"] = _floats(colour)
            corners = (self._unit(quad_corners(light.position, *light.frame(), light.size / 2.0))
                       if light else PARKED)
            self._set_area(slot, corners)

    def _set_lights(self, lights: list[Light], environment: Environment) -> None:
        for kind in LIGHT_KINDS:
            chosen = [light for light in lights if light.kind == kind]
            for index in range(MAX_LIGHTS):
                self._set_light(kind, f"{kind}{index}",
                                chosen[index] if index < len(chosen) else None)
        self.params["environment.data"] = mi.TensorXf(envmap_radiance(environment))

    def render(self, camera: Camera, lights: list[Light], environment: Environment,
               seed: int) -> RenderedView:
        """Path trace one view with the sampler seeded by `seed`."""
        if self.mesh is None:
            raise RuntimeError("load a mesh before rendering")
        if self.scene is None or self.size != (camera.width, camera.height):
            self._build((camera.width, camera.height))
        sensor = self._set_camera(camera)
        self._set_lights(lights, environment)
        self.params.update()
        mi.render(self.scene, sensor=sensor, seed=seed)
        layers = {name: np.array(bitmap) for name, bitmap in sensor.film().bitmap().split()}
        with single_threaded_blas():
            return _view(layers, camera, self.center, self.radius)


def _view(layers: dict[str, np.ndarray], camera: Camera, center: np.ndarray,
          radius: float) -> RenderedView:
    """Colour, coverage, z-depth and camera-frame normals from the film's layers, whose AOVs
    are coverage-weighted sums (0 for samples that miss) in the unit frame."""
    rgba, positions, normals = layers["<root>"], layers["pp"], layers["nn"]
    coverage = np.clip(rgba[..., 3], 0.0, 1.0)
    rows, cols = np.nonzero(coverage > 0)
    share = coverage[rows, cols][:, None].astype(np.float64)
    world = center + radius * (positions[rows, cols] / share)
    points = world @ camera.rotation.T + camera.world_to_camera[:3, 3]
    camera_normals = face_camera(normals[rows, cols] @ camera.rotation.T, points, camera)
    depth = np.zeros(coverage.shape, dtype=np.float32)
    depth[rows, cols] = points[:, 2]
    normal_image = np.zeros((*coverage.shape, 3), dtype=np.float32)
    normal_image[rows, cols] = camera_normals
    rgb = np.round(linear_to_srgb(rgba[..., :3]) * 255.0).astype(np.uint8)
    return RenderedView(rgb=rgb, alpha=np.round(coverage * 255.0).astype(np.uint8), depth=depth,
                        normals=normal_image)
