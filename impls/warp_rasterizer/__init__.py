"""``warp_rasterizer``: a triangle rasterizer written as Warp kernels on the CPU.

One file per stage: ``vertex`` (model -> view -> clip; matrices; sphere tessellation), ``clip``
(homogeneous near plane + guard band), ``raster`` (setup, edge functions with the top-left rule,
z-buffer / visibility buffer), ``interpolate`` (perspective-correct or affine weights, depth
formats), ``shade`` (Whitted shading per pixel), ``shadow_map``, ``reflections`` (planar passes,
cube maps), ``settings`` (the knobs, table in ``RasterizerSettings``), ``renderer``.
``python -m rastray.impls.warp_rasterizer [WIDTH]`` runs a headless example. Materials, lights,
textures and the uv rule, the BRDFs and light incidence are the shared ones
(``rastray.impls.warp_common``), so its shading differs from the raytracer's only in visibility
(shadow maps, planar reflections / cube maps, tessellated spheres).

Threads: each pass bins its triangles to row ranges (triangle chunks on the pool; on the calling
thread when the views hold few triangles), then row bands clear, rasterise and shade on the pool;
a band only writes its own rows, and one CPU launch runs serially, so the z-buffer has no write
races. Without cube maps (whose texels the main view's mirrors read across bands) one job per
band runs raster, shadow requests and shading of its rows for every view (raster: the main
view, then the planar passes; shading: the deepest planar passes first, the main view last)
with no barrier between them: an unlit frame is one pool stage after the bins, a
lit one three (band raster + requests, shadow faces, band shading, where each band is shaded
in ``renderer.SHADE_SPLIT`` parts from the queue). The band count follows the
frame's work (``renderer.BAND_US``: a 32^2 frame is one band, run on the calling thread; at most 2
per thread), counted from the triangles the warm-up frame's bins kept (each band re-walks the
binned triangles: the smoke spheres' 48^2 view bins 38146 and keeps 742, one band), and bands
are cut by work, not rows: the scene is fixed at setup, so the warm-up frame's coverage per
row places the cuts (the ant covers rows 67-511 of its 512^2 frame). The pool's stages
(``tiles.TilePool.map``) run on the calling thread and ``threads - 1`` pool threads.

Per frame (renderer.py): the views (main, planar passes inside their stencils, cube-map faces)
are rasterised first; the main view marks the cube-map texels its mirrors read and every view's
shaded samples mark the shadow-map texels their lookups read (texel marks, stamped per frame so nothing is
cleared, when the lookups touch a small part of the maps; else a rectangle per face); shadow
faces are rasterised only there (tiles and triangles that meet no marked texel are skipped, a
face no lookup reads is not drawn), so a map costs what is read, not its resolution; in every
masked view (shadow faces with texel marks, cube-map faces, planar stencils) a triangle whose
bin box holds no marked texel is skipped before its setup (``raster.masked_box``) and a span
is trimmed to its first and last marked texel; the cube maps' shadow requests and shading
run a thread per texel the mirror requests listed (``Mirrors.cube_list``), not per texel of
every face; a pass transforms only the vertices of the shapes its clusters bin; then
cube-map texels (only the marked ones), planar passes and the main view are shaded. What is
never read is never computed, so the image is the same as with full maps. Where the frame's
time goes: ``python tests/bench/raster_profile.py`` (per stage). Shadow maps store float32
depth (their format: distance to the light); back faces of spheres and of closed, outward-
oriented meshes (``renderer.closed_outward``: the ant, the 1e5 icosphere, box_room's boxes)
seen from outside are culled in the bin (the visible surface of a closed one is always a front
face: frames identical, or a back face that leaked through now shows the front face, as in the
raytracer); shapes whose bounding sphere is outside a view's planes are not binned.
``depth_format='float64'`` rasterises float64
clip positions (clipping, divide, setup) and renders camera-relative: the scene is shifted by
-eye in float64 on the host, so the float32 shading stages (world positions, lights, shadow
maps) hold small coordinates and a scene 1e6 from the origin renders as at the origin.
``max_depth`` counts mirror bounces as the raytracer does (a path that needs more is black):
planar mirrors get a reflected pass per path of mirrors up to that length (``reflections``),
each drawn inside a stencil of its parent's samples on its mirror, so a level costs the pixels
it shows; curved mirrors keep one cube-map level, seen from the main view only.

What Warp's CPU backend can do (``tests/bench/raster_simd_micro.py``, 512^2, one thread):
it compiles kernels with clang for the host (AVX2 / AVX-512VL), and a fixed-length
``wp.types.vector(length=8, ...)`` becomes packed ymm code; a kernel body small enough to be
inlined into Warp's task loop is vectorised across threads (``dst = 2 src``: 0.8 ns a thread,
1.7 ns as a loop inside one thread, whose stores may alias), a real one is not. Measured: three edge functions x 16 triangles per pixel 10.9 ns
scalar float64, 11.2 float32, 6.3 vec8 float64, 5.5 vec8 float32; a fragment's perspective
setup 4.3 ns with nine float64 divides, 1.8 with two (``raster.frag_weights``), 2.4 in scalar
float32, 4.3 / 2.2 as vec8 float64 / float32; a shadow texel's depth (sqrt, divide) 1.5 ns
scalar, 1.7 as vec8 (no vector sqrt: an 8-lane loop). So vec8 float64 buys nothing where the
scalar loop's iterations are already independent (the core overlaps them); it pays where the
scalar loop is a chain carried from fragment to fragment, as the raster's was (a conditionally
computed M^-1, branches, nine divides: ~20 ns a fragment). There, two divides, M^-1 out of the
loop and vec8 lanes for spans of >= 4 fragments made the raster stage 1.5x faster with
bit-identical frames; float32 setup (2x) would change depth and weights, so it is not used.
Edge functions cost nothing inside a span (solved once per row, then exact integer steps).
Kernel-thread entry (``tests/bench/raster_warp_micro.py``; issue 14's suspect): each CPU
kernel thread copies its argument struct (``wp_contiguous_args = *_wp_args``) and binds every
argument to a local (``var_geo = _wp_args->geo``: the shade kernel's five structs are ~40
arrays), and vec/mat locals are zero-initialised. Measured, it costs little (clang drops what the body
never reads): a shading-like kernel with two structs of 13 arrays ran 12.6 ns a pixel with a
pixel per thread, 15.4 with a span of 64 per thread. The real shading kernel looped over
spans of 64 pixels ran as fast as a pixel per thread (and 3-9% faster than the same loop over
spans of one: the loop costs, not the thread), so shading and requests keep a pixel per
thread; the raster takes 16 triangles per thread (-2-3% on the 1e5 icosphere, 0 on the ant).
What did cost: splitting a ``wp.func`` in two that pass the big structs and a vec4 between
them (``shadow_visibility`` as ``shadow_test(shadow_depth())``: +8% on a lit pixel). The per-triangle cost is the triangle's
own work (``raster_warp_micro``: a 512^2 grid of 2-pixel triangles, 195 ns each; cutting the
kernel short after each part: entry + prologue 30, setup 25, row walk -- edge functions, span
trim, M^-1 at the first covered sample -- 110, fragments 30). Per fragment, the lane loop after the vec8 setup was a third of the raster stage; the
stored depth as vec8 too (zfromw select, clamp, encode) left it testing and writing only
(raster stage -20% on box_room and the ant, bit-identical). Lit pixels: a shadow lookup
(face, matrix, divides, bias) is ~30 ns, a third of a lit pixel; texel-mark requests already
run it, so they keep it per sample and light (``shadow_map.shadow_depth``) and shading only
tests it (so the marks need no margin: one texel per lookup, not nine; with a mark per texel
row of a tile, the smoke room's shadow faces went 2.1 -> 0.6 ms); rectangle requests (dense reads: the ant and box_room at 512^2) do not, as running
the lookup there cost more than shading saved. Rectangle requests walk rows instead of a thread
per sample (``shade.shadow_request_rows``): a run of one triangle along a row is a 3D segment,
whose texels on a face lie between its ends' when both ends are surely on that face (a face's
cone is convex; 1% off its edges), so only the ends are projected (the ant: 215k samples, 4.6k
runs), by pieces of 8 samples or per sample where not sure; the ends' box grows by the margin
+ 1 (the samples between are rounded): requests 7.2 -> 1.2 ms on the ant, 8.4 -> 1.2 on
box_room (1 thread CPU), rectangles one texel wider, frames identical. A lit pixel's shading
on the ant (1 thread, before this round 69 ns): lighting without the lookup ~24 ns, the lookup
~38, of which the cube face's branches (and ``d[ax]``, an indexed vector, through memory)
~12: picked with selects (``shadow_map.cube_face``) shading went 16.7 -> 14.6 ms, and the
lookup specialised on the scene's light kinds and the PCF width
(``shadow_map.visibility_func``: the other kind's branch and depth, the PCF loop, lit / 1)
17.7 -> 16.7. A fixed texel instead of the lookup's (no tx, ty, no scattered read) saves 3.7 ms
of the ant's shading, 9 of box_room's (memory-bound there). Tried and dropped: shading in
column-major strips of 4-16 rows for locality in the maps (ant 6-12% slower, box_room within
noise), transparent huge pages for the faces' 24 MB (madvise: no change, not TLB-bound), and
texel marks at 512^2 again against the cheaper rectangles (box_room 60.4 vs 53.8 ms, the ant
35.2 vs 21.5: their requests, 23 and 16 ms, scatter four stores per marked texel; box_room's
shadow faces would drop 29 -> 17 ms). Two threads: on this 2-vCPU machine a
throughput-bound kernel (eight independent multiply-add chains) scales 1.60x, a latency-bound
chain 1.81-1.86x, a 64 MB copy 1.46-1.71x, when the other vCPU is idle; when another job holds
it, a render's two threads run at 1.0x and its thread CPU time itself grows (up to 2x: shared
core resources), so 2-thread ratios are quoted only from quiet runs. And where the threads
run matters: this machine's scheduler wakes a thread on the waker's vCPU (40 of 40 wake-ups
after the caller had been busy; ``sched_getcpu`` logged per band), so with the calling thread
waiting on two pool threads both often ran on one vCPU, their bands one after the other: in
``raster_speed``'s round-robin (``settle()`` before each frame) 2 vs 1 thread was bimodal,
box_room 512^2 unlit 3.7 or 6.6 ms (1 thread 6.1), the ant 3.5 or 5.7 (1 thread 5.1). Now
``TilePool.map`` runs jobs on the caller and ``threads - 1`` helpers whose affinity excludes
the caller's vCPU while it works: box_room 3.5 ms (IQR 3.4-3.8; 1.62-1.75x), the ant 3.4 ms
(1.41-1.55x; before and after, 1 and 2 threads interleaved, 31 frames each, two runs); lit
frames, 1.75x when the machine is quiet, are unchanged. On a loaded machine (another job on
the other vCPU) every 2-thread figure falls toward 1.0x, before and after alike.
Tiny frames (the smoke suite; ``raster_profile.py --threads 1 --cpu``, this machine, thread
CPU ms before -> after the texel lists, coarse mask tests, vertex ranges and band recount):
spheres 48^2 (three spheres of 20480 triangles, 13 passes) 18.4 -> 12.9 (cube-map raster 4.28
-> 1.52, their requests + shading 2.04 -> 0.71, shadow faces 3.53 -> 2.67, transforms 1.05 ->
0.50), example 64^2 19.6 -> 14.6, phong 64x32 11.9 -> 11.0; in ``raster_speed.py`` (2
threads) spheres 12.1 -> 8.6 ms, example 12.4 -> 9.1, phong 9.0 -> 7.8. What is left is per
triangle, in every pass that bins it (about 100 triangles a pixel at 48^2): a bin 35-45 ns
(thread entry and store 6, loads, outcodes and back face 15, projection, box and guard band
11: 6.0 ms of spheres' 12.9), a band's walk past a triangle 8 ns, the shadow raster's coarse
test of a triangle in its rows ~40 ns, the setup and texel walk of one that meets a marked
texel ~280 ns (phong: 2.3 of its 5.0 ms of shadow faces). Tried and dropped: vertices
renumbered in the faces' order (bins 3% faster), a branch-free ``masked_box`` (7% slower), a
small box walked directly in ``shadow_tri`` (1.9x slower on phong: the kernel compiled worse),
a serial scan listing each cube face's marked texels (1.8 ns a texel: as dear as a thread
per texel; the mirror requests list them as they mark instead).
Visibility frames (issue 14, llvmpipe as the peer; 1 thread CPU ms, old and new interleaved,
``raster_profile.py --threads 1 --cpu``): box_room 512^2 unlit 5.8 -> 2.0 (raster 3.6 -> 1.4,
shade 2.1 -> 0.5), the ant 4.8 -> 2.0 (raster 2.8 -> 1.4, shade 1.9 -> 0.5), frames identical. What did it, in order: the vec8 chunk's depth test and writes as vectors
in Warp's language with ``warp_common.simd``'s one-movmsk masks (raster box_room 3.9 -> 2.7);
the whole chunk -- setup, test, blend stores -- as one C snippet of clang vector code
(``raster.frag_chunk8``, 3.6 -> 1.9: Warp's vec8 code was split into odd lane groups with
spills; a per-lane ``__builtin_fmin`` loop in the snippet did not vectorise and made it
slower, 4.9, so clamps are vector ``?:`` whose only difference from fmin, a NaN lane, is a
lane outside the depth range, never written); no bbuf writes where nothing reads the
weights (1.97 -> 1.80); sixteen lanes, prefetch and fewer blends (1.8 -> 1.7); the span ends
trimmed four steps at a time (``trim_lo``: the loop's per-edge sign branches mispredicted;
1.69 -> 1.50, the ant 1.46 -> 1.37; the shadow raster too); no z_ndc range test for a
triangle whose vertices are all in the depth range (``zsafe``: 1.50 -> 1.38). Unlit flat meshes are shaded a
row per thread (``shade.unlit_rows_kernel``): reusing a run's lookups 2.1 -> 1.06, eight
pixels in clang vector code 0.54. Left (box_room): the chunks' work ~1.0 ms of the raster
(their compute: two divide pairs per chunk; the compare after the zbuf load, a cache miss,
~5% of a frame's samples in perf), the rest of the raster 0.35 (clear 0.08, per row and
triangle setup), shading 0.5 of which its stores (four AOVs, 32 B a pixel) 0.2 and the 12% of
chunks where the triangle changes 0.14. Tried and dropped: fixed eight-pixel steps in shading
(no change), two-run chunks picked as vectors (0.51 -> 0.48 ms: not worth the code),
``VEC_MIN`` 1-3 (no change), more bands on one thread (2: +0.05 ms, 4: +0.2). 2 threads:
the best frames are 1.42 ms (box_room; bands 0.53-0.66 ms CPU each, 0.1 ms of transforms,
bins and pool start before them), medians 1.7-2.0 with the bands' CPU time 1.5x that of the
best (both vCPUs busy: this code is throughput-bound now, cf. the 1.60x above), so 2 vs 1
thread is 1.0-1.7x from run to run and llvmpipe's own figure moves 1.2-2.1 ms.
Other limits measured: a launch replayed ~1.5-8 us, a stage barrier 30-120 us; box_room's lit
shading runs 2x faster when every shadow-map read hits one texel (memory-bound on 4 MB
faces), but an 8 x 8-tiled texel layout made shading and the shadow raster 1.45x slower.

Public API (kept stable; the stability suite uses the low-level call)::

    WarpRasterizer(RasterizerSettings(...))      # the Renderer "warp_rasterizer"
    rasterize(positions_clip, indices, width, height, settings=None, *, count_writes=True,
              near=0.01, far=1000.0, threads=None, z_from_w=False) -> RasterResult
        # clip-space (N, 4) positions (OpenGL: x_ndc = x/w, y up, z_ndc in [-1, 1]), (T, 3)
        # indices, the shared samples of settings.spp; RasterResult arrays are (H, W, S):
        # count (fragments generated per sample: 1 everywhere a closed surface is drawn once),
        # depth (view depth decoded from the z-buffer, inf where empty), stored (raw z-buffer),
        # prim (triangle index, -1 empty), weights (H, W, S, 3) and stats (clipped, dropped,
        # fragments).

Conventions: sample k of pixel (x, y) at (x + ox_k, y + oy_k) (rastray.scenes.camera.sample_offsets),
NDC x = 2 sx / W - 1, y = 1 - 2 sy / H: exactly the rays of scenes.Camera. With spp > 1 one
extra fragment per pixel at the centre gives the AOVs. Depth AOV = view depth decoded from the
chosen depth format (so its error is that format's resolution); prim_id global (a tessellated
sphere reports its sphere's id); normal = interpolated/face normal, a sphere's analytic one.
"""
from .raster import RasterResult, rasterize
from .renderer import WarpRasterizer
from .settings import RasterizerSettings

__all__ = ["WarpRasterizer", "RasterizerSettings", "rasterize", "RasterResult"]
