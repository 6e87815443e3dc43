"""Plan: a suite (or scene files) -> cells = scene x renderer x settings, plus the references
they need. A renderer that cannot model a feature the scene requires yields an ``unsupported``
cell naming the features; one that cannot run here an ``unavailable`` cell with the reason.
Never a silent skip. Settings are validated here, before anything runs."""
from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field

from rastray.harness.timing import TimingSettings
from rastray.impls import base


@dataclass(frozen=True)
class Cell:
    cell_id: str
    scene_name: str
    scene_key: str
    scene_spec: dict          # {"generator": name, "params": {...}} or {"file": path}
    impl: str
    settings: dict            # every field of the renderer's Settings
    settings_label: str
    planned_status: str = "ok"   # ok | unsupported | unavailable
    reason: str = ""

    @property
    def spp(self) -> int:
        return int(self.settings.get("spp", 1))


@dataclass(frozen=True)
class RefJob:
    scene_key: str
    scene_name: str
    scene_spec: dict
    mode: str                 # visibility | whitted | path
    spp: int
    role: str                 # visibility | whitted | whitted_hi | path

    @property
    def ref_id(self) -> str:
        return f"{self.scene_key}-{self.mode}-{self.spp}spp"


@dataclass
class Plan:
    suite_name: str
    cells: list[Cell]
    refs: list[RefJob]
    scenes: dict = field(default_factory=dict)        # scene_key -> Scene
    reference: dict = field(default_factory=dict)     # max_depth (None: the provider's), hi_spp, path_spp
    timing: dict = field(default_factory=lambda: TimingSettings().as_dict())  # TimingSettings fields

    def refs_for(self, scene_key: str, spp: int) -> dict[str, RefJob]:
        out = {}
        for r in self.refs:
            if r.scene_key != scene_key:
                continue
            if r.role == "whitted" and r.spp != spp:
                continue
            out[r.role] = r
        return out


def slug(text: str, n: int = 40) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "scene"
    return s[:n]


def settings_hash(settings: dict) -> str:
    return hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:8]


def expand_settings(entry) -> list[dict]:
    """A suite's renderer entry: a list of dicts, or {"sweep": [...], "grid": {k: [...]}}."""
    if entry is None or (isinstance(entry, tuple) and not entry):  # absent, or run = false
        return [{}]
    if isinstance(entry, (list, tuple)):
        return [dict(d) for d in entry] or [{}]
    out = [dict(d) for d in entry.get("sweep", [])]
    grid = entry.get("grid")
    if grid:
        keys = sorted(grid)
        for combo in itertools.product(*(grid[k] if isinstance(grid[k], list) else [grid[k]] for k in keys)):
            out.append(dict(zip(keys, combo)))
    return out or [{}]


def scene_spec(ss) -> dict:
    if getattr(ss, "file", None):
        # a file scene may carry width/height overrides from the suite
        return {"file": str(ss.file), "params": dict(ss.params or {})}
    return {"generator": ss.generator, "params": dict(ss.params or {})}


def build_plan(suite, impls: list[str] | None = None, *, source: str = "") -> Plan:
    """Expand ``suite`` (rastray.scenes.suite.Suite) for the renderers ``impls`` (default: every one)."""
    # a renderer the suite turns off (``run = false``) runs only when --impl names it
    names = list(impls) if impls else [n for n in base.names() if suite.renderers.get(n) != ()]
    for n in names:
        base.get(n)  # raises KeyError naming the registered ones
    classes = {n: base.get(n) for n in names}
    avail = {n: cls.available() for n, cls in classes.items()}
    sweeps: dict[str, list] = {}
    for n, cls in classes.items():
        entries = expand_settings(suite.renderers.get(n))
        objs = []
        for i, d in enumerate(entries):
            try:
                objs.append(cls.Settings.from_dict(d, source=f"{source or suite.name} [renderers.{n}] entry {i}"))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"suite {suite.name}: renderer {n}: {exc}") from exc
        # a sweep may name the defaults twice: keep each settings point once
        seen, uniq = set(), []
        for s in objs:
            k = s.to_json()
            if k not in seen:
                seen.add(k)
                uniq.append(s)
        sweeps[n] = uniq
    # defaults live in one place each: the reference provider's max depth, TimingSettings
    reference = {"max_depth": None, "hi_spp": 0, "path_spp": 0, "path_scenes": []}
    reference.update(getattr(suite, "reference", {}) or {})
    timing = TimingSettings.from_dict(getattr(suite, "timing", {}) or {},
                                      source=f"{source or suite.name} [timing]").as_dict()

    cells: list[Cell] = []
    refs: dict[str, RefJob] = {}
    scenes = {}
    for ss in suite.scenes:
        sc = ss.scene
        scenes[sc.key] = sc
        spec = scene_spec(ss)
        spps = set()
        for n, cls in classes.items():
            ok, why = avail[n]
            points = sweeps[n] if getattr(ss, "sweep", True) else [cls.Settings()]
            for s in points:
                d = s.to_dict()
                cid = f"{slug(sc.name)}-{sc.key[:6]}--{n}--{settings_hash(d)}"
                label = s.label()
                if not ok:
                    cells.append(Cell(cid, sc.name, sc.key, spec, n, d, label, "unavailable", why))
                    continue
                r = cls(s)
                missing = r.supports(sc)
                if missing:
                    cells.append(Cell(cid, sc.name, sc.key, spec, n, d, label, "unsupported",
                                      "missing features: " + ", ".join(missing)))
                    continue
                cells.append(Cell(cid, sc.name, sc.key, spec, n, d, label))
                spps.add(int(d.get("spp", 1)))
        if not spps:
            continue
        jobs = [RefJob(sc.key, sc.name, spec, "visibility", 1, "visibility")]
        jobs += [RefJob(sc.key, sc.name, spec, "whitted", p, "whitted") for p in sorted(spps)]
        hi = int(reference.get("hi_spp") or 0)
        if hi:
            jobs.append(RefJob(sc.key, sc.name, spec, "whitted", hi, "whitted_hi"))
        pspp = int(reference.get("path_spp") or 0)
        pscenes = reference.get("path_scenes") or []
        # path tracing needs something that emits: an unlit scene is black under it
        if pspp and "unlit" not in sc.requires and (not pscenes or sc.name in pscenes):
            jobs.append(RefJob(sc.key, sc.name, spec, "path", pspp, "path"))
        for j in jobs:
            # a role is per (scene, spp); the same file may serve two roles (whitted and whitted_hi)
            refs[f"{j.ref_id}-{j.role}"] = j
    return Plan(suite.name, cells, list(refs.values()), scenes, reference, timing)
