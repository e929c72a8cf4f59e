"""OpenGL objects of the raster back end: the headless context, GLSL programs and the
framebuffers of one image size (multisampled geometry targets and resolved outputs)."""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from OpenGL import GL  # noqa: E402
from OpenGL.GL.shaders import compileProgram, compileShader  # noqa: E402

SAMPLES = 4
# Multisampled: sRGB albedo, world normals as (n + 1) / 2, z-depth at the pixel centre; then
# the depth buffer.
GEOMETRY_TARGETS = (GL.GL_RGBA8, GL.GL_RGB10_A2, GL.GL_R32F)
# Resolved, each read straight into its output array: premultiplied sRGB, coverage,
# camera-frame normal, z-depth (format and type of glReadPixels after each).
RESOLVE_TARGETS = ((GL.GL_RGBA8, GL.GL_RGB, GL.GL_UNSIGNED_BYTE),
                   (GL.GL_R8, GL.GL_RED, GL.GL_UNSIGNED_BYTE),
                   (GL.GL_RGBA32F, GL.GL_RGB, GL.GL_FLOAT),
                   (GL.GL_R32F, GL.GL_RED, GL.GL_FLOAT))

def gl_context() -> object:
    """A current headless OpenGL context on the platform PYOPENGL_PLATFORM names."""
    platform = os.environ["PYOPENGL_PLATFORM"]
    if platform == "egl":
        from pyrender.platforms import egl

        device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
        context = egl.EGLPlatform(8, 8, device=device)
    elif platform == "osmesa":
        from pyrender.platforms.osmesa import OSMesaPlatform

        context = OSMesaPlatform(8, 8)
    else:
        raise ValueError(f"unsupported PYOPENGL_PLATFORM {platform!r}: use egl or osmesa")
    context.init_context()
    context.make_current()
    return context


class Program:
    """A linked GLSL program and its uniform locations, looked up once."""

    def __init__(self, vertex: str, fragment: str) -> None:
        self.id = compileProgram(compileShader(vertex, GL.GL_VERTEX_SHADER),
                                 compileShader(fragment, GL.GL_FRAGMENT_SHADER), validate=False)
        self.locations: dict[str, int] = {}

    def location(self, name: str) -> int:
        if name not in self.locations:
            self.locations[name] = GL.glGetUniformLocation(self.id, name)
        return self.locations[name]


def colour_attachments(count: int) -> list[int]:
    """The first `count` colour attachment points of a framebuffer."""
    return [GL.GL_COLOR_ATTACHMENT0 + i for i in range(count)]


def check_framebuffer(name: str) -> None:
    """Raise RuntimeError unless the bound framebuffer is complete."""
    status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
    if status != GL.GL_FRAMEBUFFER_COMPLETE:
        raise RuntimeError(f"the {name} framebuffer is incomplete (status {status:#x})")


@dataclass
class Targets:
    """The framebuffers of one image size: the multisampled geometry targets (textures, read
    by the resolve passes), and the resolved outputs with the mark depth buffer."""

    width: int
    height: int
    geometry: int
    resolved: int
    textures: list[int]
    renderbuffers: list[int]

    @classmethod
    def create(cls, width: int, height: int) -> Targets:
        geometry = int(GL.glGenFramebuffers(1))
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, geometry)
        formats = (*GEOMETRY_TARGETS, GL.GL_DEPTH_COMPONENT32F)
        attachments = [*colour_attachments(len(GEOMETRY_TARGETS)), GL.GL_DEPTH_ATTACHMENT]
        textures = [int(t) for t in GL.glGenTextures(len(formats))]
        for texture, internal, attachment in zip(textures, formats, attachments, strict=True):
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, texture)
            GL.glTexImage2DMultisample(GL.GL_TEXTURE_2D_MULTISAMPLE, SAMPLES, internal, width,
                                       height, GL.GL_TRUE)
            GL.glFramebufferTexture2D(GL.GL_FRAMEBUFFER, attachment,
                                      GL.GL_TEXTURE_2D_MULTISAMPLE, texture, 0)
        check_framebuffer("geometry")
        resolved = int(GL.glGenFramebuffers(1))
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, resolved)
        formats = (*(target[0] for target in RESOLVE_TARGETS), GL.GL_DEPTH_COMPONENT16)
        attachments = [*colour_attachments(len(RESOLVE_TARGETS)), GL.GL_DEPTH_ATTACHMENT]
        renderbuffers = [int(r) for r in GL.glGenRenderbuffers(len(formats))]
        for renderbuffer, internal, attachment in zip(renderbuffers, formats, attachments,
                                                      strict=True):
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, renderbuffer)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, internal, width, height)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, attachment, GL.GL_RENDERBUFFER,
                                         renderbuffer)
        check_framebuffer("resolve")
        return cls(width, height, geometry, resolved, textures, renderbuffers)

    def release(self) -> None:
        GL.glDeleteFramebuffers(2, [self.geometry, self.resolved])
        GL.glDeleteTextures(self.textures)
        GL.glDeleteRenderbuffers(len(self.renderbuffers), self.renderbuffers)
