"""GLSL 3.30 core programs, generated per scene (the GL counterpart of ``wp.static``: a scene
pays only for the features it requires).

* ``surface``: the main view, a planar-mirror pass (``PLANAR``: vertices reflected, fragments
  behind the mirror's plane discarded, the view direction mirrored back) or the AOV-only
  pixel-centre pass of spp > 1 (``AOV_ONLY``). Outputs: 0 linear rgb, 1 view depth, 2 world
  normal, 3 prim_id + 1 (0 = miss: an integer target clears to 0 reliably).
* ``aux``: a cube-map face seen from a curved mirror's centre (``AUX``: mirrors black, the
  mirror itself not drawn), one sample per texel at its centre.
* ``shadow``: depth only, one face per viewport of its light's atlas (point lights: 3 x 2 faces); ``gl_FragDepth`` = distance / far (point lights: distance to the light,
  directional: depth along the light), the quantity ``warp_rasterizer`` stores, so the bias acts
  on the same number.
* ``accumulate``: a full-screen triangle adding one sample pass, weighted 1/spp.

The shading is ``warp_rasterizer/shade.py`` line for line (two-sided, Lambert, normalized Phong,
delta lights, shadow-map lookup with normal offset + slope bias + PCF, checker / bilinear image /
vertex-colour albedo, albedo when unlit), in float32 like it.
"""
from __future__ import annotations

FN_WIDTH = 4096  # texels per row of the face-normal texture (indexed by triangle)

SURFACE_VS = """
in vec3 in_pos;
uniform mat4 u_clip;   // world -> clip of the pass (jittered; planar passes: reflection first)
out vec3 v_pos;
#if HAS_NRM
in vec3 in_nrm;
out vec3 v_nrm;
#endif
#if HAS_UV
in vec2 in_uv;
out vec2 v_uv;
#endif
#if HAS_COL
in vec3 in_col;
out vec3 v_col;
#endif
void main() {
    v_pos = in_pos;
#if HAS_NRM
    v_nrm = in_nrm;
#endif
#if HAS_UV
    v_uv = in_uv;
#endif
#if HAS_COL
    v_col = in_col;
#endif
    gl_Position = u_clip * vec4(in_pos, 1.0);
}
"""

SURFACE_FS = """
in vec3 v_pos;
#if HAS_NRM
in vec3 v_nrm;
#endif
#if HAS_UV
in vec2 v_uv;
#endif
#if HAS_COL
in vec3 v_col;
#endif
layout(location = 0) out vec4 o_rgb;
layout(location = 1) out float o_depth;
layout(location = 2) out vec3 o_nrm;
layout(location = 3) out int o_prim;

const float INV_PI = 0.3183098861837907;

// per shape (indexed by u_shape, one draw per shape)
uniform int u_shape;
uniform ivec4 u_sh_info[NSHAPES];   // kind (0 flat, 1 smooth, 2 sphere), prim0, tri0, planar slot
uniform ivec2 u_sh_mat[NSHAPES];    // material (0 diffuse, 1 phong, 2 mirror), texture kind
uniform vec3 u_sh_kd[NSHAPES];      // albedo / kd (checker: color0)
uniform vec4 u_sh_ks[NSHAPES];      // ks, exponent
uniform vec4 u_sh_c1[NSHAPES];      // checker color1, scale
uniform vec3 u_sh_tint[NSHAPES];
uniform vec3 u_sh_center[NSHAPES];
uniform sampler2D u_fn;             // face normals, FN_WIDTH per row
uniform sampler2D u_img;            // the shape's image texture (bound per draw)

uniform vec3 u_eye;
uniform vec3 u_cam_eye;             // the camera (the depth AOV: along its forward axis)
uniform vec3 u_fwd;
uniform vec4 u_plane;               // planar pass: mirror plane (n, d)
uniform float u_plane_side;
uniform float u_plane_eps;

#if NLIGHTS > 0
uniform int u_lkind[NLIGHTS];       // 0 point, 1 directional
uniform vec3 u_lpos[NLIGHTS];       // point: position; directional: travel direction
uniform vec3 u_lval[NLIGHTS];       // intensity or irradiance
uniform int u_face0[NLIGHTS];       // first shadow-map face, -1 without one
#endif
#if NFACES > 0
uniform mat4 u_sm_mat[NFACES];
uniform vec3 u_sm_eye[NFACES];
uniform vec3 u_sm_fwd[NFACES];
uniform float u_sm_texel[NFACES];
uniform float u_sm_far[NFACES];
uniform ivec2 u_sm_off[NFACES];     // the face's corner in its light's atlas
uniform float u_bias;
SM_SAMPLERS
#endif
#if NCUBE > 0
uniform mat4 u_cube_mat[6 * NCUBE];  // world -> clip per cube-map face
uniform vec3 u_cube_center[NCUBE];
CU_SAMPLERS
vec3 cube_fetch(int face, ivec2 t) {
CU_FETCH
    return vec3(0.0);
}

vec3 cube_lookup(int slot, vec3 r) {
    // warp_rasterizer's reflections.cube_lookup: the face of r's major axis, bilinear, clamped
    int ax = 0;
    if (abs(r.y) > abs(r.x)) ax = 1;
    if (abs(r.z) > abs(r[ax])) ax = 2;
    int face = 2 * ax;
    if (r[ax] < 0.0) face = face + 1;
    vec3 q = u_cube_center[slot] + r;
    int f = slot * 6 + face;
    vec4 c = u_cube_mat[f] * vec4(q, 1.0);
    float fs = float(CUBE_SIZE);
    float tx = (c.x / c.w * 0.5 + 0.5) * fs - 0.5;
    float ty = (0.5 - 0.5 * c.y / c.w) * fs - 0.5;
    int x0 = int(floor(tx));
    int y0 = int(floor(ty));
    float fx = tx - float(x0);
    float fy = ty - float(y0);
    int xa = clamp(x0, 0, CUBE_SIZE - 1);
    int xb = clamp(x0 + 1, 0, CUBE_SIZE - 1);
    int ya = CUBE_SIZE - 1 - clamp(y0, 0, CUBE_SIZE - 1);      // GL rows from the bottom
    int yb = CUBE_SIZE - 1 - clamp(y0 + 1, 0, CUBE_SIZE - 1);
    vec3 top = (1.0 - fx) * cube_fetch(f, ivec2(xa, ya)) + fx * cube_fetch(f, ivec2(xb, ya));
    vec3 bot = (1.0 - fx) * cube_fetch(f, ivec2(xa, yb)) + fx * cube_fetch(f, ivec2(xb, yb));
    return (1.0 - fy) * top + fy * bot;
}
#endif
#if NPLANAR > 0
PL_SAMPLERS
vec3 planar_fetch(int slot, ivec2 t) {
PL_FETCH
    return vec3(0.0);
}
#endif

vec2 sphere_uv(vec3 d) {
    float u = atan(d.y, d.x) * (0.5 * INV_PI);
    if (u < 0.0) u = u + 1.0;
    float v = acos(clamp(d.z, -1.0, 1.0)) * INV_PI;
    return vec2(u, v);
}

vec3 checker(int s, vec2 uv) {
    float sc = u_sh_c1[s].w;
    float a = uv.x * sc;
    float b = uv.y * sc;
    if (((a - floor(a)) > 0.5) == ((b - floor(b)) > 0.5)) return u_sh_kd[s];
    return u_sh_c1[s].xyz;
}

vec3 image_lookup(vec2 uv) {
    // bilinear on texel centres with repeat, float weights (as warp_rasterizer's image_lookup)
    ivec2 wh = textureSize(u_img, 0);
    int w = wh.x;
    int h = wh.y;
    float x = uv.x * float(w) - 0.5;
    float y = uv.y * float(h) - 0.5;
    float fx0 = floor(x);
    float fy0 = floor(y);
    float fx = x - fx0;
    float fy = y - fy0;
    int x0 = int(fx0) % w;
    int y0 = int(fy0) % h;
    if (x0 < 0) x0 += w;
    if (y0 < 0) y0 += h;
    int x1 = (x0 + 1) % w;
    int y1 = (y0 + 1) % h;
    vec3 top = (1.0 - fx) * texelFetch(u_img, ivec2(x0, y0), 0).rgb + fx * texelFetch(u_img, ivec2(x1, y0), 0).rgb;
    vec3 bot = (1.0 - fx) * texelFetch(u_img, ivec2(x0, y1), 0).rgb + fx * texelFetch(u_img, ivec2(x1, y1), 0).rgb;
    return (1.0 - fy) * top + fy * bot;
}

#if NFACES > 0
float shadow_visibility(sampler2D sm, int li, vec3 p0, vec3 n, float cos_theta) {
    int face = u_face0[li];
    if (u_lkind[li] == 0) {
        vec3 d = p0 - u_lpos[li];
        int ax = 0;
        if (abs(d.y) > abs(d.x)) ax = 1;
        if (abs(d.z) > abs(d[ax])) ax = 2;
        face = face + 2 * ax;
        if (d[ax] < 0.0) face = face + 1;
    }
    float texel = u_sm_texel[face];
    if (u_lkind[li] == 0) texel = texel * dot(p0 - u_sm_eye[face], u_sm_fwd[face]);
    float cs = max(cos_theta, 1.0e-4);
    float tan_t = min(sqrt(max(1.0 - cs * cs, 0.0)) / cs, 10.0);
    float scale = u_bias * texel * float(PCF + 1) * 0.5;
    vec3 p = p0 + n * scale;          // normal offset, then a constant + slope depth bias
    float bias = scale * (1.0 + tan_t);
    vec4 c = u_sm_mat[face] * vec4(p, 1.0);
    float fs = float(SM_SIZE);
    float tx = (c.x / c.w * 0.5 + 0.5) * fs;
    float ty = (0.5 - 0.5 * c.y / c.w) * fs;   // row 0 at the top, as warp_rasterizer's maps
    float D = dot(p - u_sm_eye[face], u_sm_fwd[face]);
    if (u_lkind[li] == 0) D = length(p - u_lpos[li]);
    int ix = int(floor(tx)) - PCF / 2;
    int iy = int(floor(ty)) - PCF / 2;
    float lit = 0.0;
    float Db = D - bias;
    float far = u_sm_far[face];
    for (int dy = 0; dy < PCF; ++dy) {
        for (int dx = 0; dx < PCF; ++dx) {
            int X = clamp(ix + dx, 0, SM_SIZE - 1);
            int Y = clamp(iy + dy, 0, SM_SIZE - 1);
            // GL texel rows count from the bottom
            if (Db <= texelFetch(sm, u_sm_off[face] + ivec2(X, SM_SIZE - 1 - Y), 0).r * far) lit += 1.0;
        }
    }
    return lit / float(PCF * PCF);
}
#endif

#if NLIGHTS > 0
// one light's reflected radiance; its shadow map comes in as a sampler argument (calls are
// unrolled per light, so no shader branch picks a sampler)
#if NFACES > 0
vec3 light_term(int li, sampler2D sm, int s, int mk, vec3 alb, vec3 p, vec3 n, vec3 wo) {
#else
vec3 light_term(int li, int s, int mk, vec3 alb, vec3 p, vec3 n, vec3 wo) {
#endif
    vec3 wi;
    vec3 E;
    if (u_lkind[li] == 0) {
        vec3 dv = u_lpos[li] - p;
        float r2 = dot(dv, dv);
        wi = dv / sqrt(r2);
        E = u_lval[li] / r2;
    } else {
        wi = -u_lpos[li];
        E = u_lval[li];
    }
    float c = dot(n, wi);
    if (c <= 0.0) return vec3(0.0);
    float V = 1.0;
#if NFACES > 0
    if (u_face0[li] >= 0) V = shadow_visibility(sm, li, p, n, c);
#endif
    vec3 f = alb * INV_PI;
    if (mk == 1) {
        float e = u_sh_ks[s].w;
        vec3 rr = 2.0 * c * n - wi;
        f = f + u_sh_ks[s].xyz * ((e + 2.0) * 0.5 * INV_PI * pow(max(dot(rr, wo), 0.0), e));
    }
    return f * E * (c * V);
}
#endif

vec3 radiance(int s, vec3 p, vec3 n, vec2 uv, vec3 wo) {
    if (dot(n, wo) < 0.0) n = -n;
    int mk = u_sh_mat[s].x;
    if (mk == 2) {
#if !PLANAR && !AUX
        int slot = u_sh_info[s].w;   // >= 0 planar buffer, <= -2 cube map -slot - 2, -1 black
#if NPLANAR > 0
        if (slot >= 0) return u_sh_tint[s] * planar_fetch(slot, ivec2(gl_FragCoord.xy));
#endif
#if NCUBE > 0
        if (slot <= -2) {
            vec3 d = -wo;
            return u_sh_tint[s] * cube_lookup(-slot - 2, d - 2.0 * dot(d, n) * n);
        }
#endif
#endif
        return vec3(0.0);
    }
    vec3 alb = u_sh_kd[s];
    int tex = u_sh_mat[s].y;
#if HAS_CHECKER
    if (tex == 1) alb = checker(s, uv);
#endif
#if HAS_IMAGE
    if (tex == 2) alb = image_lookup(uv);
#endif
#if HAS_COL
    if (tex == 3) alb = v_col;
#endif
#if NLIGHTS == 0
    return alb;
#else
    vec3 L = vec3(0.0);
LIGHT_CALLS
    return L;
#endif
}

void main() {
    int s = u_shape;
    ivec4 info = u_sh_info[s];
    vec3 p = v_pos;
#if PLANAR
    if ((dot(u_plane.xyz, p) - u_plane.w) * u_plane_side <= u_plane_eps) discard;
#endif
    vec3 n;
#if HAS_UV
    vec2 uv = v_uv;
#else
    vec2 uv = vec2(0.0);
#endif
    if (info.x == 2) {
        n = normalize(p - u_sh_center[s]);
#if HAS_CHECKER || HAS_IMAGE
        uv = sphere_uv(n);
#endif
#if HAS_NRM
    } else if (info.x == 1) {
        n = normalize(v_nrm);
#endif
    } else {
        int t = info.z + gl_PrimitiveID;
        n = texelFetch(u_fn, ivec2(t % FN_WIDTH, t / FN_WIDTH), 0).xyz;
    }
    vec3 wo = normalize(u_eye - p);
#if PLANAR
    // seen through the mirror: the view direction of the point's mirror image, reflected
    vec3 pn = u_plane.xyz;
    vec3 pm = p - 2.0 * (dot(pn, p) - u_plane.w) * pn;
    vec3 wm = normalize(u_eye - pm);
    wo = wm - 2.0 * dot(wm, pn) * pn;
#endif
#if AOV_ONLY
    o_rgb = vec4(0.0);
#else
    o_rgb = vec4(radiance(s, p, n, uv, wo), 1.0);
#endif
    o_depth = dot(p - u_cam_eye, u_fwd);
    o_nrm = n;
    o_prim = (info.x == 2 ? info.y : info.y + gl_PrimitiveID) + 1;
}
"""

SHADOW_VS = """#version 330 core
in vec3 in_pos;
uniform mat4 u_clip;
out vec3 v_pos;
void main() {
    v_pos = in_pos;
    gl_Position = u_clip * vec4(in_pos, 1.0);
}
"""

SHADOW_FS = """#version 330 core
in vec3 v_pos;
uniform int u_ortho;
uniform vec3 u_eye;    // point light: the light; directional: the box's eye
uniform vec3 u_fwd;
uniform float u_far;
void main() {
    float D = u_ortho == 1 ? dot(v_pos - u_eye, u_fwd) : length(v_pos - u_eye);
    gl_FragDepth = D / u_far;
}
"""

ACCUM_VS = """#version 330 core
void main() {
    vec2 q = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(q * 2.0 - 1.0, 0.0, 1.0);
}
"""

ACCUM_FS = """#version 330 core
uniform sampler2D u_src;
uniform float u_weight;
layout(location = 0) out vec4 o_rgb;
void main() {
    o_rgb = texelFetch(u_src, ivec2(gl_FragCoord.xy), 0) * u_weight;
}
"""


def features_head(features) -> list[str]:
    """#defines of the vertex attributes and albedo kinds a scene uses (the rest is compiled out:
    fewer varyings are less triangle setup, which is llvmpipe's cost on big meshes)."""
    f = set(features)
    uv = bool(f & {"checker", "image_texture"})
    return ["#version 330 core", f"#define HAS_NRM {int('smooth_normals' in f)}",
            f"#define HAS_UV {int(uv)}", f"#define HAS_COL {int('vertex_colors' in f)}",
            f"#define HAS_CHECKER {int('checker' in f)}", f"#define HAS_IMAGE {int('image_texture' in f)}"]


def surface_vs(features) -> str:
    return "\n".join(features_head(features)) + SURFACE_VS


def surface_fs(*, features, nshapes: int, nlights: int, nfaces: int, nplanar: int, ncube: int,
               sm_size: int, cube_size: int, pcf: int, planar: bool = False,
               aov_only: bool = False, aux: bool = False) -> str:
    """The surface fragment shader of one pass kind. Shadow faces, planar buffers and cube-map
    faces are one sampler each (GLSL 3.30 indexes sampler arrays only with constants, so each
    gets a branch in its fetch function); the renderer binds them to units."""
    head = [*features_head(features),
            f"#define NSHAPES {max(nshapes, 1)}", f"#define NLIGHTS {nlights}",
            f"#define NFACES {nfaces}", f"#define NPLANAR {nplanar}", f"#define SM_SIZE {sm_size}",
            f"#define PCF {pcf}", f"#define PLANAR {int(planar)}", f"#define AOV_ONLY {int(aov_only)}",
            f"#define AUX {int(aux)}", f"#define NCUBE {ncube}", f"#define CUBE_SIZE {cube_size}",
            f"#define FN_WIDTH {FN_WIDTH}"]
    src = SURFACE_FS
    # one shadow atlas per light (a 1x1 stand-in for lights without a map)
    src = src.replace("SM_SAMPLERS", "\n".join(f"uniform sampler2D u_sm{i};" for i in range(nlights)))
    sm = (lambda i: f", u_sm{i}") if nfaces else (lambda i: "")
    src = src.replace("LIGHT_CALLS", "\n".join(
        f"    L += light_term({i}{sm(i)}, s, mk, alb, p, n, wo);" for i in range(nlights)))
    src = src.replace("PL_SAMPLERS", "\n".join(f"uniform sampler2D u_pl{i};" for i in range(nplanar)))
    src = src.replace("PL_FETCH", "\n".join(
        f"    if (slot == {i}) return texelFetch(u_pl{i}, t, 0).rgb;" for i in range(nplanar)))
    src = src.replace("CU_SAMPLERS", "\n".join(f"uniform sampler2D u_cu{i};" for i in range(6 * ncube)))
    src = src.replace("CU_FETCH", "\n".join(
        f"    if (face == {i}) return texelFetch(u_cu{i}, t, 0).rgb;" for i in range(6 * ncube)))
    return "\n".join(head) + "\n" + src
