"""Scene model: what is rendered. Frozen dataclasses, features derived from content, generators,
file IO and suites. Imports nothing from ``impls``, ``harness`` or ``reports``."""
from .camera import Camera, sample_offsets
from .errors import SceneError
from .light import DirectionalLight, PointLight
from .material import Diffuse, Mirror, Phong
from .mesh import Mesh
from .scene import Scene
from .sphere import Sphere
from .texture import Checker, ImageTexture, VertexColors

__all__ = ["Camera", "sample_offsets", "SceneError", "PointLight", "DirectionalLight", "Diffuse",
           "Phong", "Mirror", "Mesh", "Scene", "Sphere", "Checker", "ImageTexture", "VertexColors"]
