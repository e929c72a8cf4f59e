"""The rasterizing back end: one multisampled OpenGL pass, resolved and shaded in GLSL.

Per view the mesh is drawn once into a 4x multisampled framebuffer (albedo, normal and
centre-depth targets and a depth buffer); two full-screen passes then resolve it: one marks
the pixels with any covered sample in a single-sampled depth buffer, the other runs only there
(early depth test) and shades each pixel centre with the Lambertian light model the path
tracer integrates (`datagen.render.lights`: directional, point and area lights as point emitters, an
SH environment), writing each output to a target of its own type for glReadPixels to return
directly. Shading after the resolve (deferred) costs one evaluation per covered pixel,
whatever the overdraw, and no NumPy pass over the image remains. There are no shadows or
interreflections: that is what the path tracer is for. The passes in detail:
`datagen.render.backends.raster_shaders`.

Depth is exact at pixel centres: fragments run once per pixel, at its centre, so each sample
holds its triangle's z-depth there; where the triangle does not reach the centre, that value
is clamped to the depths the pixel's samples see.

Closed, outward-wound meshes seen whole from outside have their back faces culled, which
halves the geometry pass: llvmpipe shades a 4 x 4 block for every triangle that touches it,
so for a body it is the triangle count, not the pixel count, that the pass pays for, and its
fragment shader only stores.

Headless on the CPU (Mesa llvmpipe) through EGL, the default, or OSMesa: both give core
OpenGL with framebuffer objects and multisampled textures, so one path serves both. pyrender
provides only each platform's context creation.
"""

from __future__ import annotations

import ctypes
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
from OpenGL import GL  # noqa: E402

from datagen.geometry.cameras import Camera, project  # noqa: E402
from datagen.render.backends import raster_shaders as glsl  # noqa: E402
from datagen.render.backends.base import RenderedView, RenderMesh, RenderSettings  # noqa: E402
from datagen.render.backends.raster_targets import (  # noqa: E402
    GEOMETRY_TARGETS,
    RESOLVE_TARGETS,
    SAMPLES,
    Program,
    Targets,
    colour_attachments,
    gl_context,
)
from datagen.render.lights import (  # noqa: E402
    MAX_EMITTERS,
    MAX_LIGHTS,
    SH_BAND_WEIGHTS,
    SH_CONSTANTS,
    Environment,
    Light,
    emitters,
)

# Vertex layout: position, normal, sRGB colour (3 floats each), uv (2 floats).
VERTEX_FLOATS = (3, 3, 3, 2)
SAMPLER_UNITS = {"albedo_samples": 0, "normal_samples": 1, "centre_depth_samples": 2,
                 "depth_samples": 3, "albedo_texture": 4}


def projection_matrix(camera: Camera) -> np.ndarray:
    """Camera frame (OpenCV axes) to clip space, such that window pixel (u, v) is image pixel
    (u, v): x right, y down (GL's window y is the image row), pixel centres at i + 0.5."""
    (fx, _, cx), (_, fy, cy), _ = camera.K
    width, height, near, far = camera.width, camera.height, camera.near, camera.far
    P = np.zeros((4, 4))
    if camera.projection == "perspective":
        P[0, [0, 2]] = 2.0 * fx / width, 2.0 * (cx + 0.5) / width - 1.0
        P[1, [1, 2]] = 2.0 * fy / height, 2.0 * (cy + 0.5) / height - 1.0
        P[2, 2:] = (far + near) / (far - near), -2.0 * far * near / (far - near)
        P[3, 2] = 1.0
    else:
        P[0, [0, 3]] = 2.0 * fx / width, 2.0 * (cx + 0.5) / width - 1.0
        P[1, [1, 3]] = 2.0 * fy / height, 2.0 * (cy + 0.5) / height - 1.0
        P[2, 2:] = 2.0 / (far - near), -(far + near) / (far - near)
        P[3, 3] = 1.0
    return P


def vertex_array(mesh: RenderMesh) -> np.ndarray:
    """Interleaved float32 vertex attributes (n, 11) in the order of VERTEX_FLOATS."""
    material, count = mesh.material, len(mesh.vertices)
    colours = material.vertex_colors if material.texture is None else np.zeros((count, 3))
    uv = material.uv if material.texture is not None else np.zeros((count, 2))
    return np.ascontiguousarray(np.hstack([mesh.vertices, mesh.normals, colours[:, :3], uv]),
                                dtype=np.float32)


def pixel_box(vertices: np.ndarray, camera: Camera) -> tuple[tuple[int, int, int, int], bool]:
    """A window rectangle (x, y, width, height) holding every pixel the mesh can cover (the
    pixels its projected vertices span, plus one), and whether the whole mesh lies between the
    clipping planes: then nothing is clipped and the camera is outside the mesh. Without that
    the rectangle is the whole image."""
    uv, depth = project(vertices, camera)
    if not (depth > camera.near).all():
        return (0, 0, camera.width, camera.height), False
    # Per column: NumPy reduces a tall (n, 2) array along axis 0 ten times slower.
    low = [int(np.clip(np.floor(uv[:, axis].min() + 0.5) - 1, 0, size))
           for axis, size in enumerate((camera.width, camera.height))]
    high = [int(np.clip(np.floor(uv[:, axis].max() + 0.5) + 2, 0, size))
            for axis, size in enumerate((camera.width, camera.height))]
    box = low[0], low[1], high[0] - low[0], high[1] - low[1]
    return box, bool((depth < camera.far).all())


def closed_and_outward(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the surface is closed and consistently wound with outward normals: every edge
    (between vertex positions, so UV seams count as joined) is used once in each direction,
    and the enclosed volume is positive. Seen from outside, such a surface shows only its
    front faces, so back faces can be culled; only depth-test ties at the silhouette, where a
    back face can win a sample, change."""
    if len(faces) == 0:
        return False
    order = np.lexsort(vertices.T[::-1])
    first = np.r_[True, (np.diff(vertices[order], axis=0) != 0).any(axis=1)]
    position = np.empty(len(vertices), dtype=np.int64)
    position[order] = np.cumsum(first) - 1
    corners = position[faces]
    edges = corners[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    forward = np.sort(edges[:, 0] * len(vertices) + edges[:, 1])
    backward = np.sort(edges[:, 1] * len(vertices) + edges[:, 0])
    if (np.diff(forward) == 0).any() or not np.array_equal(forward, backward):
        return False
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", v0, np.cross(v1, v2))) > 0.0


class RasterBackend:
    """OpenGL rasterization with deferred Lambertian shading in GLSL."""

    name = "pyrender"

    def __init__(self, settings: RenderSettings) -> None:
        self.settings = settings
        self.context: object | None = None
        self.geometry: dict[bool, Program] = {}
        self.mark: Program | None = None
        self.shade: Program | None = None
        self.targets: Targets | None = None
        self.screen_vao = self.mesh_vao = 0
        self.buffers: list[int] = []
        self.texture: int | None = None
        self.vertices = np.zeros((0, 3))
        self.index_count = 0
        self.closed = False

    def describe(self) -> str:
        import pyrender

        self._ensure_context()
        version = GL.glGetString(GL.GL_VERSION).decode()
        renderer = GL.glGetString(GL.GL_RENDERER).decode()
        return (f"pyrender {pyrender.__version__} {os.environ['PYOPENGL_PLATFORM']} context, "
                f"OpenGL {version} on {renderer}, {SAMPLES}x multisampling, deferred "
                "Lambertian in GLSL, no shadows")

    def _ensure_context(self) -> None:
        """Make the context and compile the programs on first use; make it current always
        (another library's context may have been made current since)."""
        if self.context is not None:
            self.context.make_current()
            return
        self.context = gl_context()
        textured = glsl.GEOMETRY_FRAGMENT.replace("#version 330 core",
                                                  "#version 330 core\n#define TEXTURED", 1)
        self.geometry = {flag: Program(glsl.GEOMETRY_VERTEX, fragment)
                         for flag, fragment in ((False, glsl.GEOMETRY_FRAGMENT),
                                                (True, textured))}
        self.mark = Program(glsl.SCREEN_VERTEX, glsl.MARK_FRAGMENT.format(samples=SAMPLES))
        self.shade = Program(glsl.SCREEN_VERTEX, glsl.SHADE_FRAGMENT.format(
            samples=SAMPLES, max_directional=MAX_LIGHTS, max_emitters=MAX_EMITTERS))
        for program in (*self.geometry.values(), self.mark, self.shade):
            GL.glUseProgram(program.id)
            for name, unit in SAMPLER_UNITS.items():
                GL.glUniform1i(program.location(name), unit)
        self.screen_vao = int(GL.glGenVertexArrays(1))
        # With window y down, counter-clockwise (outward) faces turn clockwise on screen.
        GL.glFrontFace(GL.GL_CW)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)

    def load(self, mesh: RenderMesh) -> None:
        """Upload the mesh's vertices, triangles and texture, replacing the previous mesh."""
        self._ensure_context()
        self._release_mesh()
        vertices = vertex_array(mesh)
        indices = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
        self.mesh_vao = int(GL.glGenVertexArrays(1))
        GL.glBindVertexArray(self.mesh_vao)
        self.buffers = [int(b) for b in GL.glGenBuffers(2)]
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.buffers[0])
        GL.glBufferData(GL.GL_ARRAY_BUFFER, vertices.nbytes, vertices, GL.GL_STATIC_DRAW)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.buffers[1])
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, indices.nbytes, indices, GL.GL_STATIC_DRAW)
        stride, offset = vertices.shape[1] * 4, 0
        for location, size in enumerate(VERTEX_FLOATS):
            GL.glEnableVertexAttribArray(location)
            GL.glVertexAttribPointer(location, size, GL.GL_FLOAT, GL.GL_FALSE, stride,
                                     ctypes.c_void_p(offset))
            offset += size * 4
        GL.glBindVertexArray(0)
        self.vertices, self.index_count = mesh.vertices, indices.size
        self.closed = closed_and_outward(mesh.vertices, mesh.faces)
        texture = mesh.material.texture
        if texture is not None:
            self.texture = int(GL.glGenTextures(1))
            GL.glActiveTexture(GL.GL_TEXTURE0 + SAMPLER_UNITS["albedo_texture"])
            GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
            # Row 0 of a GL texture is v = 0, the bottom row of the image.
            rows = np.ascontiguousarray(np.flipud(texture[..., :3]), dtype=np.uint8)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB8, rows.shape[1], rows.shape[0], 0,
                            GL.GL_RGB, GL.GL_UNSIGNED_BYTE, rows)
            GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER,
                               GL.GL_LINEAR_MIPMAP_LINEAR)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR)

    def _release_mesh(self) -> None:
        if self.mesh_vao:
            GL.glDeleteVertexArrays(1, [self.mesh_vao])
            GL.glDeleteBuffers(len(self.buffers), self.buffers)
            self.mesh_vao, self.buffers = 0, []
        if self.texture is not None:
            GL.glDeleteTextures([self.texture])
            self.texture = None

    def _targets_for(self, width: int, height: int) -> Targets:
        if self.targets is None or (self.targets.width, self.targets.height) != (width, height):
            if self.targets is not None:
                self.targets.release()
            self.targets = Targets.create(width, height)
        return self.targets

    def render(self, camera: Camera, lights: list[Light], environment: Environment,
               seed: int) -> RenderedView:
        """Draw one view; `seed` is unused: rasterization is deterministic."""
        if not self.mesh_vao:
            raise RuntimeError("load a mesh before rendering")
        self._ensure_context()
        targets = self._targets_for(camera.width, camera.height)
        GL.glViewport(0, 0, camera.width, camera.height)
        # Nothing is drawn, resolved or read outside the mesh's pixel box; the arrays are zero
        # there already.
        box, unclipped = pixel_box(self.vertices, camera)
        self._draw_geometry(camera, targets, cull=self.closed and unclipped)
        self._draw_resolve(camera, lights, environment, targets, box)
        shape = (camera.height, camera.width)
        outputs = (np.zeros((*shape, 3), np.uint8), np.zeros(shape, np.uint8),
                   np.zeros((*shape, 3), np.float32), np.zeros(shape, np.float32))
        GL.glPixelStorei(GL.GL_PACK_ROW_LENGTH, camera.width)
        GL.glPixelStorei(GL.GL_PACK_SKIP_PIXELS, box[0])
        GL.glPixelStorei(GL.GL_PACK_SKIP_ROWS, box[1])
        for attachment, (_, layout, kind), out in zip(
                colour_attachments(len(RESOLVE_TARGETS)), RESOLVE_TARGETS, outputs, strict=True):
            GL.glReadBuffer(attachment)
            GL.glReadPixels(*box, layout, kind, out)
        rgb, alpha, normals, depth = outputs
        return RenderedView(rgb=rgb, alpha=alpha, depth=depth, normals=normals)

    def _draw_geometry(self, camera: Camera, targets: Targets, cull: bool) -> None:
        """The multisampled pass, culling back faces if `cull`: half the triangles of a closed
        mesh, each costing llvmpipe a 4 x 4 block of fragments. Only depth is cleared: the
        resolve reads the colour targets at covered samples only."""
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, targets.geometry)
        GL.glDrawBuffers(len(GEOMETRY_TARGETS), colour_attachments(len(GEOMETRY_TARGETS)))
        GL.glDisable(GL.GL_SCISSOR_TEST)  # a whole-buffer clear is llvmpipe's fast one
        GL.glDepthMask(GL.GL_TRUE)
        GL.glClearBufferfv(GL.GL_DEPTH, 0, (1.0,))
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        (GL.glEnable if cull else GL.glDisable)(GL.GL_CULL_FACE)
        program = self.geometry[self.texture is not None]
        GL.glUseProgram(program.id)
        GL.glUniformMatrix4fv(program.location("world_to_clip"), 1, GL.GL_TRUE,
                              (projection_matrix(camera) @ camera.world_to_camera)
                              .astype(np.float32))
        GL.glUniform4fv(program.location("world_to_depth"), 1,
                        camera.world_to_camera[2].astype(np.float32))
        if self.texture is not None:
            GL.glActiveTexture(GL.GL_TEXTURE0 + SAMPLER_UNITS["albedo_texture"])
            GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        GL.glBindVertexArray(self.mesh_vao)
        GL.glDrawElements(GL.GL_TRIANGLES, self.index_count, GL.GL_UNSIGNED_INT, None)

    def _draw_resolve(self, camera: Camera, lights: list[Light], environment: Environment,
                      targets: Targets, box: tuple[int, int, int, int]) -> None:
        """Within the pixel box: mark the covered pixels in the mark depth buffer (zeroing the
        outputs), then shade only those."""
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, targets.resolved)
        GL.glDrawBuffers(len(RESOLVE_TARGETS), colour_attachments(len(RESOLVE_TARGETS)))
        GL.glEnable(GL.GL_SCISSOR_TEST)
        GL.glScissor(*box)
        for unit, texture in enumerate(targets.textures):
            GL.glActiveTexture(GL.GL_TEXTURE0 + unit)
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, texture)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glBindVertexArray(self.screen_vao)
        GL.glDepthFunc(GL.GL_ALWAYS)
        GL.glUseProgram(self.mark.id)
        GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)
        GL.glDepthMask(GL.GL_FALSE)
        GL.glDepthFunc(GL.GL_GREATER)
        self._shade_uniforms(camera, lights, environment)
        GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)

    def _shade_uniforms(self, camera: Camera, lights: list[Light],
                        environment: Environment) -> None:
        """Use the shade program with this view's camera and lights."""
        program, sources = self.shade, emitters(lights)
        if len(sources.directional_toward) > MAX_LIGHTS or len(sources.positions) > MAX_EMITTERS:
            raise ValueError(f"at most {MAX_LIGHTS} lights can be rasterized")
        GL.glUseProgram(program.id)
        (fx, _, cx), (_, fy, cy), _ = camera.K
        GL.glUniform1i(program.location("perspective"), camera.projection == "perspective")
        GL.glUniform2f(program.location("focal"), fx, fy)
        GL.glUniform2f(program.location("principal"), cx, cy)
        GL.glUniform2f(program.location("clip_range"), camera.near, camera.far)
        GL.glUniformMatrix3fv(program.location("world_to_camera"), 1, GL.GL_TRUE,
                              camera.rotation.astype(np.float32))
        GL.glUniform3fv(program.location("translation"), 1,
                        camera.world_to_camera[:3, 3].astype(np.float32))
        # Irradiance coefficients of the SH basis polynomials (constants folded in).
        sh = (SH_CONSTANTS * SH_BAND_WEIGHTS)[:, None] * environment.sh
        GL.glUniform3fv(program.location("sh_irradiance"), 9, sh.astype(np.float32))
        GL.glUniform1i(program.location("directional_count"), len(sources.directional_toward))
        GL.glUniform1i(program.location("emitter_count"), len(sources.positions))
        arrays = {"directional_toward": sources.directional_toward,
                  "directional_rgb": sources.directional_rgb,
                  "emitter_position": np.c_[sources.positions, sources.oriented],
                  "emitter_direction": sources.normals, "emitter_rgb": sources.rgb}
        for name, values in arrays.items():
            if len(values):
                upload = GL.glUniform4fv if values.shape[1] == 4 else GL.glUniform3fv
                upload(program.location(name), len(values), values.astype(np.float32))
