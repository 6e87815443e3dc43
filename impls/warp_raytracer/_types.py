"""The raytracer's names for the shared types and start-up (``rastray.impls.warp_common``)."""
from rastray.impls.warp_common import F32, F64, NO_ADJOINT, Types, init, named, types_for

__all__ = ["F32", "F64", "NO_ADJOINT", "Types", "init", "named", "types_for"]
