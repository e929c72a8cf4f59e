"""GLSL of the rasterizing back end: a multisampled geometry pass, then two full-screen passes.

Geometry: per sample, the sRGB albedo, the world normal as (n + 1) / 2 and the camera z-depth
interpolated at the pixel centre (fragments run once per pixel and triangle, at the centre,
and store to every sample the triangle covers); the depth buffer holds each sample's own depth
and its coverage (1.0 where nothing was drawn). Mark: a single-sampled depth buffer gets 0
where any sample of the pixel is covered and 1 elsewhere, and the outputs are zeroed, so
nothing needs clearing. Shade: drawn at depth 0.5 with the test GREATER, so llvmpipe's early
depth test skips every 4 x 4 block without coverage before the shader runs (a branch or a
discard would not: its shaders run all lanes). For each covered pixel it averages albedo and
normal over the covered samples, takes the first covered sample's centre depth clamped to the
range of the covered samples' own depths, turns the normal toward the camera and shades the
pixel centre with `datagen.lights.irradiance`'s model. It writes the premultiplied sRGB
colour, the coverage, the camera-frame normal and the depth, each to a target of the type it
is read back in, in image row order (window y is the row).
"""

from __future__ import annotations

GEOMETRY_VERTEX = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec3 colour;
layout(location = 3) in vec2 uv;
uniform mat4 world_to_clip;
uniform vec4 world_to_depth;
out vec3 world_normal;
out vec3 albedo;
out vec2 texcoord;
out float depth;

void main() {
    world_normal = normal;
    depth = dot(world_to_depth, vec4(position, 1.0));
    albedo = colour;
    texcoord = uv;
    gl_Position = world_to_clip * vec4(position, 1.0);
}
"""

# Stores only: fragments run once per triangle and 4 x 4 block, and most triangles of a body
# cover a pixel or two, so per-fragment work is multiplied far beyond the pixel count.
GEOMETRY_FRAGMENT = """
#version 330 core
in vec3 world_normal;
in vec3 albedo;
in vec2 texcoord;
in float depth;
uniform sampler2D albedo_texture;
layout(location = 0) out vec4 out_albedo;
layout(location = 1) out vec4 out_normal;
layout(location = 2) out float out_depth;

void main() {
#ifdef TEXTURED
    out_albedo = vec4(texture(albedo_texture, texcoord).rgb, 1.0);
#else
    out_albedo = vec4(albedo, 1.0);
#endif
    out_normal = vec4(world_normal * 0.5 + 0.5, 1.0);
    out_depth = depth;
}
"""

SCREEN_VERTEX = """
#version 330 core

void main() {
    vec2 corner = vec2(float((gl_VertexID & 1) << 2), float((gl_VertexID & 2) << 1));
    gl_Position = vec4(corner - 1.0, 0.0, 1.0);
}
"""

MARK_FRAGMENT = """
#version 330 core
#define SAMPLES {samples}
uniform sampler2DMS depth_samples;
layout(location = 0) out vec4 out_colour;
layout(location = 1) out float out_coverage;
layout(location = 2) out vec4 out_normal;
layout(location = 3) out float out_depth;

void main() {{
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    float nearest = 1.0;
    for (int s = 0; s < SAMPLES; ++s)
        nearest = min(nearest, texelFetch(depth_samples, pixel, s).r);
    gl_FragDepth = nearest < 1.0 ? 0.0 : 1.0;
    out_colour = vec4(0.0);
    out_coverage = 0.0;
    out_normal = vec4(0.0);
    out_depth = 0.0;
}}
"""

SHADE_FRAGMENT = """
#version 330 core
#define SAMPLES {samples}
#define MAX_DIRECTIONAL {max_directional}
#define MAX_EMITTERS {max_emitters}
const float PI = 3.141592653589793;
uniform sampler2DMS albedo_samples;
uniform sampler2DMS normal_samples;
uniform sampler2DMS depth_samples;
uniform sampler2DMS centre_depth_samples;
uniform bool perspective;
uniform vec2 focal;
uniform vec2 principal;
uniform vec2 clip_range;
uniform mat3 world_to_camera;
uniform vec3 translation;
uniform vec3 sh_irradiance[9];
uniform int directional_count;
uniform vec3 directional_toward[MAX_DIRECTIONAL];
uniform vec3 directional_rgb[MAX_DIRECTIONAL];
uniform int emitter_count;
uniform vec4 emitter_position[MAX_EMITTERS];
uniform vec3 emitter_direction[MAX_EMITTERS];
uniform vec3 emitter_rgb[MAX_EMITTERS];
layout(location = 0) out vec4 out_colour;
layout(location = 1) out float out_coverage;
layout(location = 2) out vec4 out_normal;
layout(location = 3) out float out_depth;

float linear_depth(float window) {{
    float near = clip_range.x, far = clip_range.y;
    if (!perspective) return near + window * (far - near);
    return near * far / (far - window * (far - near));
}}

vec3 lift(vec2 image, float depth) {{
    vec2 planar = (image - principal) / focal;
    return perspective ? vec3(planar * depth, depth) : vec3(planar, depth);
}}

vec3 srgb_to_linear(vec3 srgb) {{
    return mix(srgb / 12.92, pow((srgb + 0.055) / 1.055, vec3(2.4)),
               step(vec3(0.04045), srgb));
}}

vec3 linear_to_srgb(vec3 linear) {{
    linear = clamp(linear, 0.0, 1.0);
    return mix(linear * 12.92, 1.055 * pow(linear, vec3(1.0 / 2.4)) - 0.055,
               step(vec3(0.0031308), linear));
}}

vec3 irradiance(vec3 point, vec3 normal) {{
    float x = normal.x, y = normal.y, z = normal.z;
    vec3 total = sh_irradiance[0] + sh_irradiance[1] * y + sh_irradiance[2] * z
        + sh_irradiance[3] * x + sh_irradiance[4] * (x * y) + sh_irradiance[5] * (y * z)
        + sh_irradiance[6] * (3.0 * z * z - 1.0) + sh_irradiance[7] * (x * z)
        + sh_irradiance[8] * (x * x - y * y);
    for (int i = 0; i < directional_count; ++i)
        total += max(dot(normal, directional_toward[i]), 0.0) * directional_rgb[i];
    for (int i = 0; i < emitter_count; ++i) {{
        vec3 offset = emitter_position[i].xyz - point;
        float distance2 = dot(offset, offset);
        vec3 toward = offset * inversesqrt(distance2);
        float strength = max(dot(normal, toward), 0.0) / distance2;
        if (emitter_position[i].w > 0.0)
            strength *= max(-dot(toward, emitter_direction[i]), 0.0);
        total += strength * emitter_rgb[i];
    }}
    return total;
}}

void main() {{
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    float covered = 0.0, nearest = 1.0, farthest = 0.0, centre = 0.0;
    vec3 albedo = vec3(0.0), normal = vec3(0.0);
    for (int s = 0; s < SAMPLES; ++s) {{
        float window = texelFetch(depth_samples, pixel, s).r;
        if (window < 1.0) {{
            if (covered == 0.0) centre = texelFetch(centre_depth_samples, pixel, s).r;
            nearest = min(nearest, window);
            farthest = max(farthest, window);
            covered += 1.0;
            albedo += texelFetch(albedo_samples, pixel, s).rgb;
            normal += texelFetch(normal_samples, pixel, s).xyz * 2.0 - 1.0;
        }}
    }}
    // The first covered sample's triangle at the pixel centre. Where the triangle does not
    // reach the centre its plane is extrapolated, so the value is kept within the depths the
    // pixel's samples see (which changes nothing where they surround the centre on one plane).
    float depth = clamp(centre, linear_depth(nearest), linear_depth(farthest));
    vec3 point = lift(vec2(pixel), depth);
    normal = world_to_camera * normal;
    float length_ = length(normal);
    normal = length_ > 0.0 ? normal / length_ : normal;
    vec3 toward = perspective ? -normalize(point) : vec3(0.0, 0.0, -1.0);
    normal = dot(normal, toward) < 0.0 ? -normal : normal;
    vec3 world_point = (point - translation) * world_to_camera;
    vec3 radiance = srgb_to_linear(albedo / covered) / PI
        * irradiance(world_point, normal * world_to_camera);
    float coverage = covered / float(SAMPLES);
    out_colour = vec4(linear_to_srgb(coverage * radiance), 1.0);
    out_coverage = coverage;
    out_normal = vec4(normal, 0.0);
    out_depth = depth;
}}
"""
