"""3-D previews of a scene with pyvista, rendered off-screen: meshes and spheres in their albedo,
the camera as a frustum of lines, point lights as yellow spheres, directional lights as arrows.

VTK can crash the process (no EGL/OSMesa, driver trouble), so the report builder calls
:func:`render_previews`, which runs the previews in a child process (``python -m rastray.reports.preview
--jobs FILE``) and turns any failure into "preview unavailable: reason".
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

PREVIEW_TIMEOUT_S = 60.0


def _colour(material) -> tuple:
    from rastray.scenes import Mirror
    from rastray.scenes.material import base_texture

    if isinstance(material, Mirror):
        return (0.85, 0.88, 0.95)
    tex = base_texture(material)
    if isinstance(tex, tuple):
        c = np.clip(np.asarray(tex, dtype=np.float64), 0, 1)
        return tuple(float(x) for x in np.maximum(c, 0.08))
    return (0.75, 0.75, 0.75)  # textured: neutral grey


def frustum_lines(camera, length: float) -> np.ndarray:
    """Segments (N, 2, 3): eye to the four image corners at ``length`` along forward, and the
    far rectangle."""
    f, r, u = camera.basis()
    eye = np.asarray(camera.eye, dtype=np.float64)
    t = camera.tan_half_fov
    corners = [eye + length * (f + sx * t * camera.aspect * r + sy * t * u)
               for sx, sy in ((-1, 1), (1, 1), (1, -1), (-1, -1))]
    segs = [(eye, c) for c in corners]
    segs += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    return np.asarray(segs)


def preview_scene(scene, path, *, size=(640, 480)) -> Path:
    """Draw ``scene`` with pyvista off-screen and write a PNG to ``path``; returns the path."""
    import pyvista as pv
    from rastray.scenes import DirectionalLight, Mesh

    pv.OFF_SCREEN = True
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lo, hi = scene.bounds()
    eye = np.asarray(scene.camera.eye, dtype=np.float64)
    extent = float(np.linalg.norm(hi - lo)) or 1.0
    centre = 0.5 * (lo + hi)
    p = pv.Plotter(off_screen=True, window_size=(int(size[0]), int(size[1])))
    p.set_background("white")
    for s in scene.shapes:
        if isinstance(s, Mesh):
            faces = np.hstack([np.full((s.num_triangles, 1), 3), s.indices]).ravel()
            mesh = pv.PolyData(np.asarray(s.positions, dtype=np.float64), faces)
            p.add_mesh(mesh, color=_colour(s.material), smooth_shading=s.normals is not None,
                       show_edges=s.num_triangles <= 400, edge_color="#555555", line_width=0.5)
        else:
            sph = pv.Sphere(radius=s.radius, center=tuple(s.center), theta_resolution=32,
                            phi_resolution=16)
            p.add_mesh(sph, color=_colour(s.material), smooth_shading=True)
    # the frustum reaches to the scene's far side so it reads at any scale
    length = float(np.linalg.norm(centre - eye))
    segs = frustum_lines(scene.camera, length)
    pts = segs.reshape(-1, 3)
    lines = np.hstack([[2, 2 * i, 2 * i + 1] for i in range(len(segs))])
    p.add_mesh(pv.PolyData(pts, lines=lines), color="#1f77b4", line_width=2)
    p.add_mesh(pv.Sphere(radius=0.02 * extent, center=tuple(eye)), color="#1f77b4")
    for li in scene.lights:
        if isinstance(li, DirectionalLight):
            d = np.asarray(li.direction)
            start = centre - d * 0.9 * extent
            p.add_mesh(pv.Arrow(start=tuple(start), direction=tuple(d), scale=0.4 * extent),
                       color="#ff9f1c")
        else:
            p.add_mesh(pv.Sphere(radius=0.03 * extent, center=tuple(li.position)), color="#ffd60a")
            p.add_mesh(pv.PolyData(np.asarray([li.position, centre], dtype=np.float64),
                                   lines=[2, 0, 1]), color="#ffd60a", line_width=1)
    # look at everything (scene, camera, lights) from above and beside the camera
    pts_all = [lo, hi, eye] + [np.asarray(li.position) for li in scene.lights
                               if not isinstance(li, DirectionalLight)]
    allp = np.asarray(pts_all)
    c_all = 0.5 * (allp.min(0) + allp.max(0))
    r_all = float(np.linalg.norm(allp.max(0) - allp.min(0))) or 1.0
    f, r, u = scene.camera.basis()
    view = -f * 0.6 + r * 0.8 + u * 0.7
    view /= np.linalg.norm(view)
    p.camera_position = [tuple(c_all + view * 1.6 * r_all), tuple(c_all), tuple(u)]
    p.camera.view_angle = 40.0
    p.screenshot(str(path))
    p.close()
    return path


def scene_from_row(generator, scene_params):
    """Rebuild a scene from the results columns ``generator`` and ``scene_params`` (through the
    run directory's owner, rastray.harness.store, as every reader does)."""
    from rastray.harness.store import build_scene, spec_from_row

    return build_scene(spec_from_row({"generator": generator, "scene_params": scene_params}))


def _run_jobs(jobs: list[dict]) -> list[dict]:
    out = []
    for job in jobs:
        try:
            scene = scene_from_row(job["generator"], job["scene_params"])
            preview_scene(scene, job["path"], size=tuple(job.get("size", (640, 480))))
            out.append({"path": job["path"], "ok": True, "reason": ""})
        except Exception as exc:
            out.append({"path": job["path"], "ok": False, "reason": f"{type(exc).__name__}: {exc}"})
    return out


def _cache_key(job: dict) -> str:
    """What a preview depends on: the scene (its content key, generator and parameters), the
    image size, this module's source and the pyvista / VTK versions."""
    import hashlib
    from importlib import metadata

    def ver(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return ""

    src = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    blob = json.dumps({"scene_key": job["scene_key"], "generator": job.get("generator"),
                       "scene_params": job.get("scene_params"),
                       "size": list(job.get("size", (640, 480))), "source": src,
                       "pyvista": ver("pyvista"), "vtk": ver("vtk")}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _cache_dir() -> Path:
    from rastray.harness import env

    return env.cache_dir() / "previews"


def _cached(key: str) -> Path | None:
    """The cached preview, verified (a PNG that decodes completely), else None; a damaged entry
    is removed."""
    p = _cache_dir() / f"{key}.png"
    if not p.is_file():
        return None
    try:
        from PIL import Image

        with Image.open(p) as im:
            im.load()
            if im.format != "PNG" or min(im.size) < 1:
                raise ValueError("not a PNG")
        return p
    except Exception:
        p.unlink(missing_ok=True)
        return None


def render_previews(jobs: list[dict], *, timeout: float | None = None, cache: bool = True) -> list[dict]:
    """Render ``jobs`` ({generator, scene_params, path, size}) in one child process.

    Returns one {path, ok, reason} per job; a crash or timeout of the child marks every job it
    did not finish as unavailable with the reason, and the report goes on. With ``cache``, a job
    that names its ``scene_key`` gets the preview rendered before for the same scene content,
    size, code and library versions, copied from ``$RASTRAY_CACHE/previews`` (verified: a PNG
    that decodes; a damaged one is removed and rendered again) instead of rendering it again."""
    if not jobs:
        return []
    import shutil

    done: dict[str, dict] = {}
    todo = []
    for j in jobs:
        use = cache and bool(j.get("scene_key"))  # only a job that names its scene's content key
        key = _cache_key(j) if use else ""
        hit = _cached(key) if use else None
        if hit is not None:
            Path(j["path"]).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(hit, j["path"])
            done[j["path"]] = {"path": j["path"], "ok": True, "reason": "", "cached": True}
        else:
            todo.append((j, key))
    res = _render_in_child([j for j, _ in todo], timeout=timeout) if todo else []
    for (j, key), r in zip(todo, res):
        done[j["path"]] = r
        if key and r.get("ok") and Path(j["path"]).is_file():
            try:
                d = _cache_dir()
                d.mkdir(parents=True, exist_ok=True)
                tmp = d / f".{key}.{os.getpid()}.tmp"
                shutil.copyfile(j["path"], tmp)
                os.replace(tmp, d / f"{key}.png")
            except OSError:
                pass  # a cache that cannot be written costs the next report a render
    return [done[j["path"]] for j in jobs]


def _render_in_child(jobs: list[dict], *, timeout: float | None = None) -> list[dict]:
    import tempfile

    if timeout is None:  # start-up (VTK import) plus a generous budget per scene
        timeout = PREVIEW_TIMEOUT_S + 15.0 * len(jobs)

    with tempfile.TemporaryDirectory(prefix="rastray-preview-") as td:
        jf, rf = Path(td) / "jobs.json", Path(td) / "results.json"
        jf.write_text(json.dumps(jobs))
        env = dict(os.environ)
        # -P: the current folder is not put first on sys.path, so a user's project with its own
        # scenes/ or reports/ (or rastray/) folder cannot shadow the installed package
        safe = ["-P"] if sys.version_info >= (3, 11) else []
        try:
            r = subprocess.run([sys.executable, *safe, "-m", "rastray.reports.preview", "--jobs", str(jf),
                                "--results", str(rf)], capture_output=True, text=True,
                               timeout=timeout, env=env)
            why = "" if r.returncode == 0 else (
                f"preview process exited with status {r.returncode}: "
                + ((r.stderr or r.stdout).strip().splitlines() or [""])[-1][:300])
        except subprocess.TimeoutExpired:
            why = f"preview process timed out after {timeout:.0f} s"
        try:
            done = {d["path"]: d for d in json.loads(rf.read_text())}
        except (OSError, ValueError):
            done = {}
    return [done.get(j["path"]) or {"path": j["path"], "ok": False, "reason": why or "no result"}
            for j in jobs]


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m rastray.reports.preview",
                                 description="Render scene previews (used by the report builder).")
    ap.add_argument("--jobs", required=True)
    ap.add_argument("--results", required=True)
    a = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    jobs = json.loads(Path(a.jobs).read_text())
    res = []
    for job in jobs:  # results are written after every job so a crash keeps the finished ones
        res += _run_jobs([job])
        tmp = Path(a.results).with_suffix(".tmp")
        tmp.write_text(json.dumps(res))
        os.replace(tmp, a.results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
