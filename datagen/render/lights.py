"""Light sampling and the Lambertian light model both back ends agree on.

Every light is parametrized by the irradiance it delivers at the object's centre (W/m^2 on a
surface facing it), so directional, point and area lights of the same draw look equally bright;
`Light.intensity` converts to each kind's native unit. The environment is always a real
spherical-harmonics radiance of order 2 (9 x 3 coefficients in the mesh's frame); an "ambient"
environment is the special case with only the constant term. Colours are linear RGB.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from datagen.geometry.cameras import Camera, project
from datagen.geometry.sphere import fibonacci_sphere
from datagen.render.camera_sampling import UP_AXES, orbit_direction

LIGHT_KINDS = ("directional", "point", "area")
ENVIRONMENT_CHOICES = ("ambient", "sh", "mixed")
# Grid side of the point samples that stand in for an area light where a back end has no area
# lights of its own (the rasterizer): 3 x 3 is within a few percent beyond two light sizes.
AREA_SAMPLES = 3
# Area lights are redrawn until none of these grid points is in view: a visible emitter would
# show up in the image and the mask.
VISIBILITY_GRID = 5
MAX_PLACEMENT_TRIES = 200
MAX_LIGHTS = 8
# Point emitters of MAX_LIGHTS area lights: what the rasterizer's shader has room for.
MAX_EMITTERS = MAX_LIGHTS * AREA_SAMPLES**2
# Real SH basis constants of order 2 (Ramamoorthi and Hanrahan 2001) and the clamped-cosine
# convolution weights per band that turn radiance coefficients into irradiance.
SH_CONSTANTS = np.array([0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392,
                         1.092548, 0.546274])
SH_BAND_WEIGHTS = np.array([np.pi] + [2.0 * np.pi / 3.0] * 3 + [np.pi / 4.0] * 5)


@dataclass(frozen=True, eq=False)
class Light:
    """One light. `direction` is the direction light travels (toward the object); `position`
    is `distance` behind the centre along it (for a directional light only a reference)."""

    kind: str
    colour: np.ndarray
    irradiance: float
    direction: np.ndarray
    position: np.ndarray
    distance: float
    size: float

    @property
    def area(self) -> float:
        return self.size**2

    @property
    def intensity(self) -> float:
        """Native strength: irradiance (directional, W/m^2), radiant intensity (point, W/sr) or
        radiance (area, W/m^2/sr) that delivers `irradiance` at the centre."""
        if self.kind == "directional":
            return self.irradiance
        if self.kind == "point":
            return self.irradiance * self.distance**2
        return self.irradiance / (np.pi * square_view_factor(self.size / 2.0, self.distance))

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Two unit axes spanning an area light's square; its normal is `direction`."""
        helper = np.array([0.0, 0.0, 1.0]) if abs(self.direction[2]) < 0.9 else np.eye(3)[0]
        u = np.cross(self.direction, helper)
        u /= np.linalg.norm(u)
        return u, np.cross(self.direction, u)

    def grid(self, n: int) -> np.ndarray:
        """Centres of an n x n grid of cells over an area light's square (n*n, 3)."""
        u, v = self.frame()
        steps = ((np.arange(n) + 0.5) / n - 0.5) * self.size
        a, b = np.meshgrid(steps, steps, indexing="ij")
        return self.position + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v


@dataclass(frozen=True, eq=False)
class Environment:
    """Distant light: radiance L(w) = sum_k sh[k] * Y_k(w), never negative."""

    kind: str
    sh: np.ndarray

    def radiance(self, directions: np.ndarray) -> np.ndarray:
        """Radiance (n, 3) arriving from unit world directions (n, 3)."""
        return sh_basis(directions) @ self.sh

    def irradiance(self, normals: np.ndarray) -> np.ndarray:
        """Irradiance (n, 3) on surfaces with unit world normals (n, 3); exact for order 2."""
        return sh_basis(normals) @ (SH_BAND_WEIGHTS[:, None] * self.sh)


@dataclass(frozen=True)
class LightRanges:
    """Ranges lights are drawn from. Irradiance in W/m^2 at the centre, distances and sizes in
    bounding radii, elevations in degrees above the horizontal plane of the `up` axis;
    `ambient` is the environment's mean radiance and `sh_variation` the strength of its
    directional part relative to that mean."""

    count: tuple[int, int] = (1, 3)
    kinds: tuple[str, ...] = LIGHT_KINDS
    elevation_deg: tuple[float, float] = (0.0, 75.0)
    irradiance: tuple[float, float] = (1.5, 5.0)
    distance: tuple[float, float] = (2.5, 5.0)
    area_size: tuple[float, float] = (0.5, 1.5)
    saturation: float = 0.15
    environment: str = "mixed"
    ambient: tuple[float, float] = (0.2, 0.6)
    sh_variation: float = 0.8
    up: str = "z"

    def __post_init__(self) -> None:
        if not 0 <= self.count[0] <= self.count[1] <= MAX_LIGHTS:
            raise ValueError(f"light count range {self.count} must be ordered within "
                             f"[0, {MAX_LIGHTS}]")
        unknown = set(self.kinds) - set(LIGHT_KINDS)
        if unknown or not self.kinds:
            raise ValueError(f"light kinds must be some of {LIGHT_KINDS}, not {self.kinds}")
        if self.environment not in ENVIRONMENT_CHOICES:
            raise ValueError(f"environment must be one of {ENVIRONMENT_CHOICES}")
        if self.up not in UP_AXES:
            raise ValueError(f"up axis must be one of {sorted(UP_AXES)}, not {self.up!r}")
        for name, (low, high), floor in (("irradiance", self.irradiance, 0.0),
                                         ("light distance", self.distance, 1.5),
                                         ("area light size", self.area_size, 0.01),
                                         ("ambient", self.ambient, 0.0)):
            if not floor <= low <= high:
                raise ValueError(f"{name} range ({low}, {high}) must be ordered and >= {floor}")
        if not -90.0 <= self.elevation_deg[0] <= self.elevation_deg[1] <= 90.0:
            raise ValueError("light elevation range must be ordered within [-90, 90]")
        if not 0.0 <= self.saturation <= 1.0 or self.sh_variation < 0.0:
            raise ValueError("saturation must lie in [0, 1] and sh_variation be >= 0")


def square_view_factor(half_side: float, distance: float) -> float:
    """View factor from a small patch to a parallel square of half-side `half_side` centred
    `distance` above it (four corner rectangles of the classic closed form), so a square of
    radiance L delivers irradiance pi * L * factor to the patch."""
    x = half_side / distance
    root = np.sqrt(1.0 + x * x)
    corner = (x / root * np.arctan(x / root) * 2.0) / (2.0 * np.pi)
    return float(4.0 * corner)


def sh_basis(directions: np.ndarray) -> np.ndarray:
    """The 9 real SH basis functions of order 2 at unit directions (n, 3) -> (n, 9)."""
    x, y, z = directions[:, 0], directions[:, 1], directions[:, 2]
    return SH_CONSTANTS * np.stack(
        [np.ones_like(x), y, z, x, x * y, y * z, 3.0 * z * z - 1.0, x * z, x * x - y * y], axis=1
    )


def _tint(rng: np.random.Generator, saturation: float) -> np.ndarray:
    """A colour of random hue and saturation up to `saturation`, brightest channel 1."""
    hue, sat = rng.random(), rng.uniform(0.0, saturation)
    return np.array(colorsys.hsv_to_rgb(hue, sat, 1.0))


def _in_view(points: np.ndarray, camera: Camera) -> bool:
    """Whether any point lies in front of the camera and inside the image."""
    uv, depth = project(points, camera)
    inside = ((depth > 0) & (uv[:, 0] > -0.5) & (uv[:, 0] < camera.width - 0.5)
              & (uv[:, 1] > -0.5) & (uv[:, 1] < camera.height - 0.5))
    return bool(inside.any())


def _draw_light(rng: np.random.Generator, center: np.ndarray, radius: float,
                ranges: LightRanges) -> Light:
    kind = str(rng.choice(ranges.kinds))
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    elevation = np.radians(rng.uniform(*ranges.elevation_deg))
    distance = rng.uniform(*ranges.distance) * radius
    size = rng.uniform(*ranges.area_size) * radius
    toward_light = orbit_direction(azimuth, elevation, ranges.up)
    return Light(
        kind=kind,
        colour=_tint(rng, ranges.saturation),
        irradiance=float(rng.uniform(*ranges.irradiance)),
        direction=-toward_light,
        position=center + distance * toward_light,
        distance=float(distance),
        size=float(size) if kind == "area" else 0.0,
    )


def _placed_light(rng: np.random.Generator, center: np.ndarray, radius: float, camera: Camera,
                  ranges: LightRanges) -> Light:
    """Draw one light, redrawing area lights the camera would see."""
    for _ in range(MAX_PLACEMENT_TRIES):
        light = _draw_light(rng, center, radius, ranges)
        if light.kind != "area" or not _in_view(light.grid(VISIBILITY_GRID), camera):
            return light
    raise ValueError("could not place an area light outside the view; use smaller area lights "
                     "or larger light distances")


def sample_environment(rng: np.random.Generator, ranges: LightRanges) -> Environment:
    """An ambient or SH environment; the directional part is scaled down just enough that the
    radiance is nowhere negative."""
    use_sh = rng.random() < 0.5
    kind = {"ambient": "ambient", "sh": "sh"}.get(ranges.environment,
                                                  "sh" if use_sh else "ambient")
    mean = rng.uniform(*ranges.ambient) * _tint(rng, ranges.saturation)
    higher = rng.normal(size=(8, 3)) * ranges.sh_variation * mean
    sh = np.zeros((9, 3))
    sh[0] = mean / SH_CONSTANTS[0]
    if kind == "sh":
        directional = sh_basis(fibonacci_sphere(2048))[:, 1:] @ (higher / SH_CONSTANTS[0])
        lowest = directional.min(axis=0)
        limit = np.where(lowest < 0, mean / np.maximum(-lowest, 1e-12), np.inf).min()
        sh[1:] = higher / SH_CONSTANTS[0] * min(1.0, 0.95 * limit)
    return Environment(kind, sh)


def sample_lights(rng: np.random.Generator, center: np.ndarray, radius: float, camera: Camera,
                  ranges: LightRanges) -> tuple[list[Light], Environment]:
    """The lights and environment of one view, every choice from `rng`."""
    count = int(rng.integers(ranges.count[0], ranges.count[1] + 1))
    lights = [_placed_light(rng, center, radius, camera, ranges) for _ in range(count)]
    return lights, sample_environment(rng, ranges)


@dataclass(frozen=True, eq=False)
class Emitters:
    """Lights as the light model evaluates them. Directional: the unit direction toward each
    light and its irradiance per channel. Point emitters (point lights, and the cells of each
    area light's AREA_SAMPLES x AREA_SAMPLES grid): position, radiant intensity per channel
    (W/sr; an area cell's share of the light), and for area cells (`oriented` 1) the emitter's
    normal, whose cosine also weights the cell."""

    directional_toward: np.ndarray
    directional_rgb: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    oriented: np.ndarray
    rgb: np.ndarray


def emitters(lights: list[Light]) -> Emitters:
    """The directional lights and point emitters of `lights`."""
    directional = [light for light in lights if light.kind == "directional"]
    positions, normals, oriented, rgb = [], [], [], []
    for light in lights:
        if light.kind == "point":
            positions.append(light.position[None])
            normals.append(np.zeros((1, 3)))
            oriented.append([0.0])
            rgb.append(light.intensity * light.colour[None])
        elif light.kind == "area":
            cells = light.grid(AREA_SAMPLES)
            positions.append(cells)
            normals.append(np.broadcast_to(light.direction, cells.shape))
            oriented.append(np.ones(len(cells)))
            rgb.append(np.broadcast_to(light.intensity * light.area / len(cells) * light.colour,
                                       cells.shape))
    return Emitters(
        directional_toward=np.array([-light.direction for light in directional]).reshape(-1, 3),
        directional_rgb=np.array([light.intensity * light.colour
                                  for light in directional]).reshape(-1, 3),
        positions=np.concatenate(positions) if positions else np.zeros((0, 3)),
        normals=np.concatenate(normals) if normals else np.zeros((0, 3)),
        oriented=np.concatenate(oriented) if oriented else np.zeros(0),
        rgb=np.concatenate(rgb) if rgb else np.zeros((0, 3)),
    )


def irradiance(points: np.ndarray, normals: np.ndarray, lights: list[Light],
               environment: Environment) -> np.ndarray:
    """Unshadowed irradiance (n, 3) at world points with unit normals: the rasterizer's light
    model, which its shader evaluates per pixel (a diffuse surface reflects albedo / pi times
    this)."""
    total = environment.irradiance(normals)
    sources = emitters(lights)
    for toward, rgb in zip(sources.directional_toward, sources.directional_rgb, strict=True):
        total += np.outer(np.clip(normals @ toward, 0.0, None), rgb)
    for position, normal, oriented, rgb in zip(sources.positions, sources.normals,
                                               sources.oriented, sources.rgb, strict=True):
        offset = position - points
        distance2 = np.einsum("ij,ij->i", offset, offset)
        toward = offset / np.sqrt(distance2)[:, None]
        strength = np.clip(np.einsum("ij,ij->i", normals, toward), 0.0, None) / distance2
        if oriented:
            strength *= np.clip(-toward @ normal, 0.0, None)
        total += np.outer(strength, rgb)
    return total
