"""The environment: which Mitsuba variant runs here, and with which libLLVM.

Dr.Jit's LLVM backend needs libLLVM >= 17; with an older one it *aborts the process* on the first
render ("Cannot select ... fminimum"). So, before anything imports drjit, :func:`prepare` finds
the newest libLLVM >= 17 on the machine, confirms in a throw-away subprocess that an LLVM variant
really renders with it (the verdict is cached on disk, keyed by library path, size, mtime and the
Mitsuba version), and exports::

    DRJIT_LIBLLVM_PATH=<that library>        RASTRAY_MITSUBA_VARIANT=llvm_ad_rgb

or, when no suitable library works, ``RASTRAY_MITSUBA_VARIANT=scalar_rgb`` with a warning
(~10x slower, but it never aborts). ``rastray.impls.mitsuba_reference`` reads the variant from the
environment. ``rastray doctor`` prints what was chosen and why.
"""
from __future__ import annotations

import glob
import json
import os
import platform
import re
import subprocess
import sys
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

MIN_LLVM = 17
LLVM_VARIANT = "llvm_ad_rgb"
SCALAR_VARIANT = "scalar_rgb"
_SEARCH = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*", "/usr/lib/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*", "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib",
    "/usr/local/opt/llvm/lib/libLLVM*.dylib",
)


@dataclass
class EnvInfo:
    variant: str
    llvm_path: str | None
    llvm_version: int | None
    reason: str
    candidates: list = field(default_factory=list)


def cache_dir() -> Path:
    d = Path(os.environ.get("RASTRAY_CACHE", Path.home() / ".cache" / "rastray"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def llvm_version_of(path: str) -> int | None:
    """Major version from the file name (libLLVM-19.so, libLLVM.so.19.1, llvm-19/lib/...)."""
    name = os.path.basename(path)
    for pat in (r"libLLVM-(\d+)", r"libLLVM\.so\.(\d+)", r"libLLVM\.(\d+)\.dylib"):
        m = re.search(pat, name)
        if m:
            return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def find_libllvm() -> list[tuple[int, str]]:
    """Every libLLVM found, as (major version, path), newest first, one path per version."""
    seen: dict[int, str] = {}
    # RASTRAY_LLVM_GLOB replaces the search (tests; unusual installs)
    only = os.environ.get("RASTRAY_LLVM_GLOB")
    for pat in ([only] if only else _SEARCH):
        for p in sorted(glob.glob(pat)):
            v = llvm_version_of(p)
            if v is None or not os.path.isfile(p):
                continue
            # prefer the shortest name (libLLVM-19.so over libLLVM-19.so.1) for a version
            if v not in seen or len(p) < len(seen[v]):
                seen[v] = p
    return sorted(seen.items(), reverse=True)


_PROBE = r"""
import os, sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
s = mi.load_dict({"type": "scene", "s": {"type": "sphere"},
                  "e": {"type": "point", "position": [0, 0, 3]}})
ray = mi.Ray3f(mi.Point3f(0, 0, 3), mi.Vector3f(0, 0, -1))
si = s.ray_intersect(ray)
import drjit as dr
dr.eval(si.t)
img = mi.render(mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
    "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 4, "height": 4}},
    "e": {"type": "constant"}, "s": {"type": "sphere"}}), spp=1)
import numpy as np
print("OK", float(np.asarray(img).mean()))
"""


def _probe(path: str, variant: str = LLVM_VARIANT, timeout: float = 120.0) -> tuple[bool, str]:
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=path)
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE, variant], env=env, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {timeout:.0f} s"
    if r.returncode == 0 and "OK" in r.stdout:
        return True, "probe rendered"
    tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [f"exit {r.returncode}"]
    return False, f"probe failed (exit {r.returncode}): {tail[0][:200]}"


def _mitsuba_version() -> str:
    try:
        from importlib.metadata import version
        return version("mitsuba")
    except Exception:
        return "missing"


def _probe_cached(path: str) -> tuple[bool, str]:
    st = os.stat(path)
    key = f"{path}|{st.st_size}|{int(st.st_mtime)}|{_mitsuba_version()}|{sys.version_info[:2]}"
    f = cache_dir() / "llvm_probe.json"
    try:
        db = json.loads(f.read_text())
    except (OSError, ValueError):
        db = {}
    if key in db:
        return tuple(db[key])  # type: ignore[return-value]
    ok, why = _probe(path)
    db[key] = [ok, why]
    tmp = f.with_suffix(".tmp")
    tmp.write_text(json.dumps(db))
    os.replace(tmp, f)
    return ok, why


_INFO: EnvInfo | None = None


def prepare(*, quiet: bool = False) -> EnvInfo:
    """Choose the Mitsuba variant and export it (idempotent). Call before importing drjit."""
    global _INFO
    if _INFO is not None:
        return _INFO
    if "drjit" in sys.modules and "RASTRAY_MITSUBA_VARIANT" not in os.environ:
        warnings.warn("drjit was imported before rastray.harness.env.prepare(); LLVM choice may not apply")
    forced = os.environ.get("RASTRAY_MITSUBA_VARIANT")
    if forced and os.environ.get("RASTRAY_ENV_DONE") == "1":
        # a parent process already decided (workers inherit the decision)
        _INFO = EnvInfo(forced, os.environ.get("DRJIT_LIBLLVM_PATH"),
                        llvm_version_of(os.environ.get("DRJIT_LIBLLVM_PATH", "")),
                        "inherited from the parent process")
        return _INFO
    cands = find_libllvm()
    info = None
    if forced == SCALAR_VARIANT:
        info = EnvInfo(SCALAR_VARIANT, None, None, "RASTRAY_MITSUBA_VARIANT=scalar_rgb was set",
                       [p for _, p in cands])
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    tried = []
    if info is None:
        order = ([(llvm_version_of(user) or 0, user)] if user else []) + \
            [(v, p) for v, p in cands if v >= MIN_LLVM and p != user]
        for v, p in order:
            if not os.path.isfile(p):
                tried.append(f"{p}: not a file")
                continue
            if v and v < MIN_LLVM:
                tried.append(f"{p}: LLVM {v} < {MIN_LLVM} (Dr.Jit would abort)")
                continue
            ok, why = _probe_cached(p)
            if ok:
                info = EnvInfo(LLVM_VARIANT, p, v or None,
                               f"libLLVM {v} at {p} ({why})", [q for _, q in cands])
                break
            tried.append(f"{p}: {why}")
    if info is None:
        found = [f"LLVM {v}" for v, _ in cands]
        why = (f"no libLLVM >= {MIN_LLVM} works here"
               + (f" (found {', '.join(found)})" if found else " (none found)")
               + (f"; tried: {'; '.join(tried)}" if tried else "")
               + ". Falling back to scalar_rgb (~10x slower). Install libllvm19 (apt-get install"
               " libllvm19) to use the LLVM variant.")
        info = EnvInfo(SCALAR_VARIANT, None, None, why, [p for _, p in cands])
        if not quiet:
            warnings.warn(f"rastray: {why}", RuntimeWarning, stacklevel=2)
    os.environ["RASTRAY_MITSUBA_VARIANT"] = info.variant
    if info.llvm_path:
        os.environ["DRJIT_LIBLLVM_PATH"] = info.llvm_path
    else:
        os.environ.pop("DRJIT_LIBLLVM_PATH", None)
    os.environ["RASTRAY_ENV_DONE"] = "1"
    _INFO = info
    return info


def egl_status(timeout: float = 60.0) -> tuple[bool, str]:
    """Whether pyvista renders off-screen here (asked in a subprocess: VTK may crash)."""
    code = ("import pyvista as pv; pv.OFF_SCREEN=True; p=pv.Plotter(off_screen=True, window_size=(32,32));"
            "p.add_mesh(pv.Sphere()); img=p.screenshot(return_img=True); p.close();"
            "import vtk; print('OK', img.shape, vtk.vtkVersion.GetVTKVersion())")
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, "pyvista off-screen render timed out"
    if r.returncode == 0 and "OK" in r.stdout:
        return True, r.stdout.strip().splitlines()[-1]
    return False, ((r.stderr or r.stdout).strip().splitlines() or [f"exit {r.returncode}"])[-1][:200]


def host_fingerprint() -> dict:
    """What timings depend on: CPU model, cores, OS, Python. Reports never mix hosts."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"hostname": platform.node(), "cpu": cpu, "cores": os.cpu_count(),
            "machine": platform.machine(), "os": platform.platform(),
            "python": platform.python_version()}


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version
    out = {}
    for pkg in ("rastray", "warp-lang", "mitsuba", "drjit", "pyvista", "vtk", "numpy", "pandas"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def doctor() -> dict:
    info = prepare(quiet=True)
    ok, egl = egl_status()
    return {"python": sys.version.split()[0], "executable": sys.executable, **versions(),
            "mitsuba_variant": info.variant, "llvm_path": info.llvm_path,
            "llvm_version": info.llvm_version, "variant_reason": info.reason,
            "llvm_candidates": info.candidates, "pyvista_offscreen": ok, "pyvista_detail": egl,
            "host": host_fingerprint()}


def info_dict() -> dict:
    return asdict(prepare(quiet=True))
