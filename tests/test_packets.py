"""Ray packets (``warp_raytracer.packet``): 8 rays per Warp thread give the one-ray kernel's
frames to the bit, on the paths a packet takes (shared or mixed watertight permutations, rays
through shared edges, spheres beside triangles, textures, float64, Moller-Trumbore); and the
native lane operations they rest on (``warp_common.simd``) against numpy."""
import numpy as np
import pytest
import warp as wp

from rastray.impls.warp_common import simd
from rastray.scenes import Camera, Diffuse, DirectionalLight, Mesh, Phong, PointLight, Scene

from test_raytracer import _mirror_box, _textured_scene, icosphere, plane, render


def _diagonal_scene(w, h):
    """A camera looking along a diagonal (x and z alike): the rays' dominant axis changes inside
    the image, so some packets mix watertight permutations (the scalar path) and others do not."""
    pos, tri = icosphere(2, 0.6, (0.0, 0.0, 0.0))
    return Scene("diag", Camera(eye=(3.0, 0.4, 3.0), target=(0, 0, 0), fov_y=70.0, width=w, height=h), shapes=(
        plane(-0.8, 4.0, Diffuse((0.5, 0.6, 0.7))),
        Mesh(pos, tri, material=Phong((0.5, 0.4, 0.3), (0.3,) * 3, 20.0))),
        lights=(PointLight((1.5, 3.0, 0.5), (12, 12, 12)), DirectionalLight((-0.2, -1, 0.3), (0.4, 0.4, 0.4))))


def _fan_scene(n):
    """Four triangles meeting at the image centre, seen straight down: pixel rays run through the
    shared diagonals and the centre vertex exactly (watertight: no pixel of the square is empty)."""
    pos = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, 0]]
    return Scene("fan", Camera(eye=(0, 0, 3.0), target=(0, 0, 0), fov_y=30.0, width=n, height=n), shapes=(
        Mesh(pos, [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], material=Diffuse((0.7, 0.7, 0.7))),),
        lights=(PointLight((0.3, 0.2, 2.0), (5, 5, 5)),))


def _packet_scenes():
    return {
        "textured": _textured_scene,
        "diagonal": lambda: _diagonal_scene(48, 32),
        "fan": lambda: _fan_scene(33),
    }


# textured: spheres beside meshes, image textures, vertex colours, smooth normals, a Phong mesh;
# diagonal: Phong, point and directional lights, mixed permutations; fan: Lambert and shadows
# through shared edges (kept to five cases: each compiles two kernels, ~7 s cold)
CASES = [(n, {}) for n in ("textured", "diagonal", "fan")] + [
    ("diagonal", dict(precision="float64")), ("fan", dict(intersector="moller_trumbore"))]


@pytest.mark.parametrize("name,combo", CASES, ids=lambda c: c if isinstance(c, str) else "-".join(c.values()) or "default")
def test_packets_give_the_one_ray_kernels_frames(name, combo):
    sc = _packet_scenes()[name]()
    a, _, sa = render(sc, packets=False, **combo)
    b, _, sb = render(sc, packets=True, **combo)
    assert sa["packets"] is False and sb["packets"] is True
    hit = a.prim_id >= 0
    assert hit.mean() > 0.1 and ((~hit).any() or name == "fan")  # non-trivial frames
    assert np.ptp(a.rgb) > 0.05
    for f in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"{name} {combo}: {f}")
    assert sa["rays"] == sb["rays"]


def test_packets_mix_permutations_on_a_diagonal_view():
    """The diagonal scene really has packets (4 x 2 pixel blocks) whose rays disagree on the
    dominant axis (so both the vector and the scalar triangle paths ran in the test above)."""
    sc = _diagonal_scene(48, 32)
    cam = sc.camera
    f, r, u = (np.asarray(v) for v in cam.basis())
    xs = (2 * (np.arange(cam.width) + 0.5) / cam.width - 1) * cam.tan_half_fov * cam.aspect
    ys = (1 - 2 * (np.arange(cam.height) + 0.5) / cam.height) * cam.tan_half_fov
    d = f + xs[None, :, None] * r + ys[:, None, None] * u
    kz = np.argmax(np.abs(d), axis=2)                      # (H, W)
    from rastray.impls.warp_raytracer.packet import LANES
    from rastray.impls.warp_raytracer.renderer import PACKET_W
    pw, ph = PACKET_W, LANES // PACKET_W
    blocks = kz[: cam.height // ph * ph, : cam.width // pw * pw].reshape(cam.height // ph, ph, -1, pw)
    blocks = blocks.transpose(0, 2, 1, 3).reshape(cam.height // ph, -1, LANES)
    mixed = (blocks != blocks[..., :1]).any(axis=2)
    assert mixed.any() and (~mixed).any()


def test_packets_leave_no_hole_through_shared_edges_and_vertices():
    f, _, st = render(_fan_scene(33))
    assert st["packets"] is True
    c = 33 // 2
    inner = f.prim_id[c - 8:c + 9, c - 8:c + 9]   # well inside the square's footprint
    assert (inner >= 0).all()
    assert len(np.unique(inner)) == 4


def test_packets_are_used_only_where_they_apply():
    """The default frame takes packets (stats say so); bvh, several samples per pixel, mirrors and
    scenes without triangles keep one ray per thread (decided from the kernel's Spec: no compile)."""
    from rastray.impls.warp_raytracer._types import types_for
    from rastray.impls.warp_raytracer.renderer import packet_ok
    from rastray.impls.warp_raytracer.shade import Spec
    from rastray.scenes import generators as g

    assert render(_fan_scene(16))[2]["packets"] is True                      # the default
    T = types_for("float32")
    spec = lambda sc, mode="bvh8", spp=1: Spec.of(sc, T, "watertight", mode, "scale_aware", spp)  # noqa: E731
    box = g.make("box_room", width=16, height=16)
    assert packet_ok(spec(box))
    assert not packet_ok(spec(box, mode="bvh")) and not packet_ok(spec(box, mode="none"))
    assert not packet_ok(spec(box, spp=4))
    assert not packet_ok(spec(_mirror_box()))
    assert not packet_ok(spec(g.make("earth_sphere", width=16, height=16)))  # spheres only


@pytest.mark.parametrize("real", [wp.float32, wp.float64], ids=["float32", "float64"])
def test_simd_lane_ops_match_numpy(real):
    from rastray.impls.warp_raytracer._types import NO_ADJOINT, init

    init()
    vmin, vmax, le, lt, eq, hmin, hmax = simd.ops(real)
    vsqrt, select = simd.lane_math(real)
    vec = wp.types.vector(length=simd.LANES, dtype=real)

    def k(a: wp.array(dtype=vec), b: wp.array(dtype=vec), omin: wp.array(dtype=vec), omax: wp.array(dtype=vec),
          masks: wp.array2d(dtype=wp.int32), red: wp.array2d(dtype=real), osel: wp.array(dtype=vec),
          osqrt: wp.array(dtype=vec)):
        t = wp.tid()
        osel[t] = select(lt(a[t], b[t]) ^ 85, a[t], b[t])
        osqrt[t] = vsqrt(wp.cw_mul(a[t], a[t]) + vec(real(0.5)))
        omin[t] = vmin(a[t], b[t])
        omax[t] = vmax(a[t], b[t])
        masks[t, 0] = le(a[t], b[t])
        masks[t, 1] = lt(a[t], b[t])
        masks[t, 2] = eq(a[t], b[t])
        masks[t, 3] = simd.lowest_bit(le(a[t], b[t]) | 256)
        red[t, 0] = hmin(a[t])
        red[t, 1] = hmax(a[t])

    k.__name__ = k.__qualname__ = f"test_simd_ops_{real.__name__}"
    kern = wp.kernel(k, module="unique", module_options=NO_ADJOINT)
    npt = np.float32 if real == wp.float32 else np.float64
    rng = np.random.default_rng(3)
    n = 200
    A = rng.integers(-3, 4, (n, 8)).astype(npt)
    B = rng.integers(-3, 4, (n, 8)).astype(npt)
    A[0, 3], B[1, 2], A[2], B[3, 5] = np.inf, -np.inf, 7.0, np.inf
    assert (A == B).any() and (A < B).any() and (A > B).any()
    outs = [wp.zeros(n, dtype=vec), wp.zeros(n, dtype=vec), wp.zeros((n, 4), dtype=wp.int32), wp.zeros((n, 2), dtype=real),
            wp.zeros(n, dtype=vec), wp.zeros(n, dtype=vec)]
    wp.launch(kern, n, [wp.array(A, dtype=vec), wp.array(B, dtype=vec)] + outs, device="cpu")
    bits = 1 << np.arange(8)
    m = outs[2].numpy()
    np.testing.assert_array_equal(outs[0].numpy(), np.minimum(A, B))
    np.testing.assert_array_equal(outs[1].numpy(), np.maximum(A, B))
    np.testing.assert_array_equal(m[:, 0], ((A <= B) * bits).sum(1))
    np.testing.assert_array_equal(m[:, 1], ((A < B) * bits).sum(1))
    np.testing.assert_array_equal(m[:, 2], ((A == B) * bits).sum(1))
    low = np.where((A <= B).any(1), np.argmax(A <= B, axis=1), 8)
    np.testing.assert_array_equal(m[:, 3], low)
    np.testing.assert_array_equal(outs[3].numpy()[:, 0], A.min(1))
    np.testing.assert_array_equal(outs[3].numpy()[:, 1], A.max(1))
    pick = (A < B) ^ ((85 >> np.arange(8)) & 1).astype(bool)
    np.testing.assert_array_equal(outs[4].numpy(), np.where(pick, A, B))
    np.testing.assert_array_equal(outs[5].numpy(), np.sqrt(A * A + npt(0.5)))
