"""Features derived from a scene's content (never declared by hand).

A renderer declares the features it supports; a cell whose scene requires more is recorded as
``unsupported`` with the missing names. Renderers specialise their kernels on these names.

=================  ============================================================
feature            present when
=================  ============================================================
visibility         always (primary visibility: depth, normal, prim_id)
meshes             the scene has a triangle mesh
spheres            the scene has an analytic sphere
unlit              there is no light: surfaces show their albedo
direct_light       there is at least one light
point_light        there is a point light
directional_light  there is a directional light
shadows            lights and something that can occlude (two shapes, or a non-planar mesh)
phong              a normalized Phong material is used
mirror             a mirror material is used
mirror_planar      a mirror on a planar mesh
mirror_curved      a mirror on a sphere or a non-planar mesh
checker            a checker texture is used
image_texture      an image texture is used
vertex_colors      vertex colours are used as albedo
smooth_normals     a mesh has per-vertex normals
textures           any texture (checker, image, vertex colours)
=================  ============================================================
"""
from __future__ import annotations

from .material import Mirror, Phong, base_texture
from .mesh import Mesh
from .sphere import Sphere
from .texture import Checker, ImageTexture, VertexColors

ALL_FEATURES = frozenset({
    "visibility", "meshes", "spheres", "unlit", "direct_light", "point_light", "directional_light",
    "shadows", "phong", "mirror", "mirror_planar", "mirror_curved", "checker", "image_texture",
    "vertex_colors", "smooth_normals", "textures",
})


def derive(scene) -> frozenset[str]:
    from .light import DirectionalLight, PointLight

    f = {"visibility"}
    shapes = scene.shapes
    if any(isinstance(s, Mesh) for s in shapes):
        f.add("meshes")
    if any(isinstance(s, Sphere) for s in shapes):
        f.add("spheres")
    if not scene.lights:
        f.add("unlit")
    else:
        f.add("direct_light")
        if any(isinstance(li, PointLight) for li in scene.lights):
            f.add("point_light")
        if any(isinstance(li, DirectionalLight) for li in scene.lights):
            f.add("directional_light")
        if len(shapes) >= 2 or any(isinstance(s, Mesh) and not s.is_planar() for s in shapes):
            f.add("shadows")
    for s in shapes:
        m = s.material
        if isinstance(m, Phong):
            f.add("phong")
        if isinstance(m, Mirror):
            f.add("mirror")
            planar = isinstance(s, Mesh) and s.is_planar()
            f.add("mirror_planar" if planar else "mirror_curved")
        tex = base_texture(m)
        if isinstance(tex, Checker):
            f.update(("checker", "textures"))
        elif isinstance(tex, ImageTexture):
            f.update(("image_texture", "textures"))
        elif isinstance(tex, VertexColors):
            f.update(("vertex_colors", "textures"))
        if isinstance(s, Mesh) and s.normals is not None:
            f.add("smooth_normals")
    return frozenset(f)
