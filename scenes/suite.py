"""Suites: which scenes to render, with which renderer settings, how to time and what reference.

A suite is a TOML file, ``scenes/suites/NAME.toml`` (``load_suite("NAME")``) or any path::

    name = "smoke"                       # optional, default: the file's stem
    description = "..."

    [timing]                             # optional; defaults below
    warmup = 1                           # untimed renders before timing
    repeats = 5                          # timed renders (median and IQR)
    timeout_s = 300                      # per cell

    [reference]                          # optional; defaults below
    max_depth = 16                       # mirror bounces of the Whitted reference (default: the
                                         # reference provider's own)
    hi_spp = 0                           # 0: none; N (a square): also a Whitted reference at N spp
    path_spp = 0                         # 0: none; N: Mitsuba path-traced reference at N spp ...
    path_scenes = []                     # ... for these scene names only (empty: every scene)

    [[scene]]
    generator = "spheres_checker"        # a name in rastray.scenes.generators.GENERATORS
    name = "spheres"                     # optional; default: the generator's scene name
    params = { width = 48, height = 48 } # optional generator parameters
    grid = { n_spheres = [2, 3] }        # optional: cartesian product, one scene per combination,
                                         # named NAME-n_spheres2 ... (params and grid merged)
    sweep = false                        # optional (default true): false runs every renderer
                                         # at its default settings only on this scene (a scene
                                         # there for cost scaling, not for the quality trade)
    [[scene]]
    file = "../data/example_scene.toml"  # a scene file (scenes/io.py), relative to this file,
                                         # as it is (the harness rebuilds it from the file alone,
                                         # so params / grid are refused here)

    [renderers.warp_raytracer]           # settings dicts to sweep, {} = the renderer's defaults
    sweep = [ {}, { spp = 4 } ]
    grid = { spp = [1, 4], precision = ["float32", "float64"] }   # cartesian product, appended
                                                                  # to sweep (duplicates dropped)
    [renderers.mitsuba_reference]
    run = false                          # not in this suite (only when --impl names it)

In a generator's ``params`` and ``grid``, ``resolution = N`` is short for ``width = N,
height = N`` (suffix ``-resN``), and a relative ``path`` (mesh_file) resolves against the suite
file's folder.

A renderer not listed under [renderers] runs once with default settings: that is the planner's
rule (this module cannot know the registered renderers; ``Suite.renderers`` lists only the
suite's). Settings dicts are validated by the harness against each renderer's Settings.
Unknown keys anywhere raise SceneError naming the suite file and the key; scene names must be
unique within a suite.
"""
from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import SceneError
from .scene import Scene

SUITES_DIR = Path(__file__).resolve().parent / "suites"
SUITE_KEYS = ("name", "description", "timing", "reference", "scene", "renderers")
SCENE_KEYS = ("generator", "file", "name", "params", "grid", "sweep")
RENDERER_KEYS = ("sweep", "grid", "run")
# The keys a suite may set. Their defaults live with their owners, not here: the timing in
# rastray.harness.timing.TimingSettings, the reference's max depth in the reference provider
# (hi_spp and path_spp default to 0: no such reference). A suite holds only what its file says.
TIMING_KEYS = ("warmup", "repeats", "timeout_s")
REFERENCE_KEYS = ("max_depth", "hi_spp", "path_spp", "path_scenes")


@dataclass(frozen=True)
class SuiteScene:
    scene: Scene
    generator: str | None     # the generator's name, None for a scene file
    params: dict              # every generator parameter after defaults (file scenes: overrides)
    file: str | None          # the scene file (absolute), None for a generator
    sweep: bool = True        # False: every renderer runs only its default settings here


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    path: str
    scenes: tuple[SuiteScene, ...]
    renderers: dict           # renderer name -> tuple of settings dicts ({} = defaults)
    reference: dict           # max_depth, hi_spp, path_spp, path_scenes
    timing: dict              # warmup, repeats, timeout_s

    def scene(self, name: str) -> SuiteScene:
        for s in self.scenes:
            if s.scene.name == name:
                return s
        raise KeyError(name)

    @property
    def scene_names(self) -> list[str]:
        return [s.scene.name for s in self.scenes]


def list_suites() -> list[str]:
    """Names of the run suites in scenes/suites (files with [[scene]] tables; other TOML files
    there, such as the stability sweeps' grids, are not run suites)."""
    import tomllib

    out = []
    for p in sorted(SUITES_DIR.glob("*.toml")):
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except Exception:
            out.append(p.stem)  # a broken suite is still a suite: load_suite will say why
            continue
        if "scene" in data:
            out.append(p.stem)
    return out


def _resolve(name_or_path) -> Path:
    s = str(name_or_path)
    if "/" not in s and "\\" not in s and not s.endswith(".toml"):
        p = SUITES_DIR / f"{s}.toml"
        if not p.is_file():
            raise SceneError(f"no suite named {s!r}; available: {', '.join(list_suites())}",
                             source=str(p), field="suite")
        return p
    p = Path(s)
    if not p.is_file():
        raise SceneError("suite file not found", source=s, field="suite")
    return p


def load_suite(name_or_path) -> Suite:
    """Read a suite by name (scenes/suites/NAME.toml) or path; build every scene."""
    import tomllib

    path = _resolve(name_or_path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except Exception as exc:
        raise SceneError(f"cannot parse: {exc}", source=src, field="file") from exc
    r = _Reader(src, path.parent)
    r.keys(data, SUITE_KEYS, "")
    name = r.text(data.get("name", path.stem), "name")
    description = r.text(data.get("description", ""), "description")
    timing = r.ints(data.get("timing", {}), TIMING_KEYS, "timing")
    if timing.get("repeats", 1) < 1:
        raise r.err("timing.repeats", "must be at least 1")
    if timing.get("timeout_s", 1) < 1:
        raise r.err("timing.timeout_s", "must be at least 1")
    reference = r.reference(data.get("reference", {}))
    entries = data.get("scene", [])
    if not isinstance(entries, list) or not entries:
        raise r.err("scene", "a suite needs at least one [[scene]] table")
    scenes: list[SuiteScene] = []
    for i, e in enumerate(entries):
        scenes += r.scenes(e, f"scene[{i}]")
    seen: dict[str, str] = {}
    for s in scenes:
        n = s.scene.name
        if n in seen:
            raise r.err("scene", f"duplicate scene name {n!r}; give one of them a 'name'")
        seen[n] = n
    missing = [n for n in reference["path_scenes"] if n not in seen]
    if missing:
        raise r.err("reference.path_scenes", f"no scene named {missing[0]!r} in this suite; "
                                             f"scenes: {', '.join(seen)}")
    renderers = r.renderers(data.get("renderers", {}))
    return Suite(name=name, description=description, path=str(path.resolve()),
                 scenes=tuple(scenes), renderers=renderers, reference=reference, timing=timing)


def _suffix(key: str, value) -> str:
    if key == "resolution":
        key = "res"
    return key + re.sub(r"[^A-Za-z0-9.+-]", "_", str(value).replace(", ", "_"))


class _Reader:
    def __init__(self, source: str, folder: Path):
        self.src = source
        self.folder = folder

    def err(self, field: str, msg: str) -> SceneError:
        return SceneError(msg, source=self.src, field=field)

    def keys(self, d, valid, field: str) -> None:
        if not isinstance(d, dict):
            raise self.err(field or "suite", f"expected a table, got {type(d).__name__} {d!r}")
        unknown = [k for k in d if k not in valid]
        if unknown:
            raise self.err(f"{field}.{unknown[0]}" if field else unknown[0],
                           f"unknown key {unknown[0]!r}; valid keys: {', '.join(valid)}")

    def text(self, v, field: str) -> str:
        if not isinstance(v, str):
            raise self.err(field, f"expected a string, got {type(v).__name__} {v!r}")
        return v

    def ints(self, d, keys: tuple, field: str) -> dict:
        self.keys(d, tuple(keys), field)
        out = {}
        for k, v in d.items():
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise self.err(f"{field}.{k}", f"expected a non-negative integer, got {v!r}")
            out[k] = v
        return out

    def reference(self, d) -> dict:
        self.keys(d, REFERENCE_KEYS, "reference")
        ints = {k: v for k, v in d.items() if k != "path_scenes"}
        out = self.ints(ints, tuple(k for k in REFERENCE_KEYS if k != "path_scenes"), "reference")
        for k in ("hi_spp", "path_spp"):
            n = out.get(k, 0)
            if k == "hi_spp" and n and int(n ** 0.5) ** 2 != n:
                raise self.err(f"reference.{k}", f"must be 0 or a square (4, 9, 16 ...), got {n}")
        ps = d.get("path_scenes", [])
        if not isinstance(ps, list) or not all(isinstance(x, str) for x in ps):
            raise self.err("reference.path_scenes", f"expected a list of scene names, got {ps!r}")
        out["path_scenes"] = list(ps)
        return out

    def grid(self, g, field: str) -> list[dict]:
        """The cartesian product of a {key: [values]} table, in key order."""
        if not isinstance(g, dict):
            raise self.err(field, f"expected a table of lists, got {type(g).__name__} {g!r}")
        for k, v in g.items():
            if not isinstance(v, list) or not v:
                raise self.err(f"{field}.{k}", f"expected a non-empty list of values, got {v!r}")
        keys = list(g)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(g[k] for k in keys))]

    def scenes(self, e, field: str) -> list[SuiteScene]:
        from . import generators
        from .io import load_scene

        self.keys(e, SCENE_KEYS, field)
        if ("generator" in e) == ("file" in e):
            raise self.err(f"{field}.generator", "a [[scene]] needs exactly one of 'generator' "
                                                 "or 'file'")
        params = e.get("params", {})
        if not isinstance(params, dict):
            raise self.err(f"{field}.params", f"expected a table, got {params!r}")
        combos = self.grid(e["grid"], f"{field}.grid") if "grid" in e else [{}]
        base = self.text(e["name"], f"{field}.name") if "name" in e else None
        sweep = e.get("sweep", True)
        if not isinstance(sweep, bool):
            raise self.err(f"{field}.sweep", f"expected true or false, got {sweep!r}")
        out = []
        for combo in combos:
            merged = {**params, **combo}
            if "resolution" in merged:  # shorthand: width = height = N
                res = merged.pop("resolution")
                merged.setdefault("width", res)
                merged.setdefault("height", res)
            if isinstance(merged.get("path"), str) and not Path(merged["path"]).is_absolute():
                merged["path"] = str((self.folder / merged["path"]).resolve())
            if "generator" in e:
                gen = self.text(e["generator"], f"{field}.generator")
                try:
                    scene = generators.make(gen, **merged)
                except SceneError as exc:
                    raise self.err(f"{field}.{'generator' if exc.field == 'generator' else 'params'}",
                                   f"{exc}") from exc
                file = None
                full = scene.meta.get("params", merged)
            else:
                rel = Path(self.text(e["file"], f"{field}.file"))
                path = rel if rel.is_absolute() else self.folder / rel
                for k in ("params", "grid"):
                    if k in e:
                        raise self.err(f"{field}.{k}", "a scene file is used as it is (the "
                                                       "harness rebuilds it from the file alone)")
                try:
                    scene = load_scene(path)
                except SceneError as exc:
                    raise self.err(f"{field}.file", f"{exc}") from exc
                gen, file, full = None, str(path.resolve()), {}
            name = base or scene.name
            if combo:
                name = "-".join([name] + [_suffix(k, v) for k, v in combo.items()])
            if name != scene.name:
                scene = scene.replace(name=name)
            out.append(SuiteScene(scene=scene, generator=gen, params=full, file=file, sweep=sweep))
        return out

    def renderers(self, d) -> dict:
        if not isinstance(d, dict):
            raise self.err("renderers", f"expected a table of renderer tables, got {d!r}")
        out = {}
        for rname, spec in d.items():
            field = f"renderers.{rname}"
            self.keys(spec, RENDERER_KEYS, field)
            run = spec.get("run", True)
            if not isinstance(run, bool):
                raise self.err(f"{field}.run", f"expected true or false, got {run!r}")
            if not run:  # not in this suite (unless `rastray run --impl` names it)
                if "sweep" in spec or "grid" in spec:
                    raise self.err(f"{field}.run", "run = false with a sweep or grid: say one or the other")
                out[rname] = ()
                continue
            sweep = spec.get("sweep", [] if "grid" in spec else [{}])
            if not isinstance(sweep, list) or not all(isinstance(s, dict) for s in sweep):
                raise self.err(f"{field}.sweep", f"expected a list of settings tables, got {sweep!r}")
            cells = [dict(s) for s in sweep]
            if "grid" in spec:
                cells += self.grid(spec["grid"], f"{field}.grid")
            unique = []
            for c in cells:
                if c not in unique:
                    unique.append(c)
            if not unique:
                raise self.err(f"{field}.sweep", "no settings to run")
            out[rname] = tuple(unique)
        return out
