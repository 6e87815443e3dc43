"""``opengl``: a peer rasterizer, OpenGL 3.3 core through moderngl on Mesa (llvmpipe) via EGL,
headless. It answers "what does a production rasterizer cost and lose here?" beside our
``warp_rasterizer``, with the same shading model and knobs.

One file per concept: ``context`` (the EGL context; ``probe`` caches whether one can be made, so
a missing moderngl or EGL is an ``unavailable`` row with the reason), ``shaders`` (GLSL generated
per scene), ``settings`` (the knobs, table in ``OpenGLSettings``), ``renderer``.

What it draws, and how it keeps the contracts (DESIGN.md):

* render targets: RGBA32F linear rgb, R32F view depth (``inf`` on a miss, set after readback),
  RGB32F world normal (unflipped; zero on a miss), R32I prim_id (``gl_PrimitiveID`` + the shape's
  ``scene.prim_offsets`` entry, one draw per shape; a tessellated sphere reports its sphere's id),
  a 32-bit float depth buffer; rows flipped on readback so row 0 is the top.
* sample positions: GL samples pixel centres; each sample k of the shared pattern
  (``scenes.camera.sample_offsets``) is a projection shifted in clip space so that image position
  (x + ox_k, y + oy_k) lands on pixel (x, y)'s centre, with the camera's own near/far. spp = n x n
  draws n^2 jittered passes averaged (additive blend, weight 1/spp); the AOVs come from one extra
  pixel-centre pass.
* shading: ``warp_rasterizer``'s model in GLSL (shaders.py): Lambert, normalized Phong, point and
  directional lights, checker / bilinear image / vertex-colour albedo, smooth normals, spheres'
  analytic normals and uvs, two-sided, albedo when unlit, barycentric uv on meshes without uvs.
* shadow maps: warp_rasterizer's faces (``shadow_map.shadow_faces``: one orthographic map per
  directional light, six 90-degree faces per point light), drawn into one 32-bit float depth
  texture per light (a point light's faces side by side, 3 x 2, each in its own viewport and
  scissor) holding distance / far (``gl_FragDepth``), looked up with warp_rasterizer's normal
  offset, slope-scaled bias and PCF (clamped inside the face). The per-light lookups are unrolled
  with the atlas as a sampler argument: llvmpipe runs a shader's branches masked, so a branch
  per face would cost every fragment every face's fetch (measured: 2.6x on a cube-map pass).
  Every texel of every face is drawn each frame (warp_rasterizer draws only the texels lookups
  read).
* culling, as warp_rasterizer: per pass, shapes whose bounding sphere is outside the view's
  frustum are not drawn, and a tessellated sphere seen from outside has its back faces culled
  (GL's face culling; reflected passes flip the winding).
* mirrors (warp_rasterizer's choice per mirror, ``reflections``): planar mirrors by a reflected
  render of the same samples to a float texture, fragments behind the mirror plane discarded;
  curved mirrors by a cube map (six float textures of ``cube_map_size``) rendered from the
  mirror's centre without the mirror and looked up bilinearly in the reflected direction (no
  parallax, as warp_rasterizer's). One level: a mirror seen in a reflection is black.
* limits, reported by ``supports()`` as ``unsupported`` with the reason: more than 256 shapes
  (per-shape uniform arrays), more than 16 texture units (2 + a shadow atlas per light + one per
  planar mirror + six per cube-mapped mirror), a point-light atlas wider than 16384 texels.
* timing: ``render()`` draws, ``ctx.finish()``es and reads back the four targets into host arrays
  allocated in ``setup()``; the context, programs, buffers, textures and framebuffers are all made
  in ``setup()``, whose warm-up frame (llvmpipe compiles shader variants on first use) is
  ``compile_s``.
"""
from .renderer import OpenGLRenderer
from .settings import OpenGLSettings

__all__ = ["OpenGLRenderer", "OpenGLSettings"]
