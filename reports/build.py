"""Run directory -> ``report/index.html`` (self-contained: works offline, opened from disk) and
``report/summary.md``.

What the page shows (sections in order): overview table (scene x renderer x settings: warm time,
speed-up, PSNR / FLIP / SSIM, status) linking to each scene; the machine, versions and command;
per scene a pyvista preview, its features, an image grid (reference, each renderer, absolute-error
heatmap, FLIP map, region masks), numbers per region and the speed/quality trade; cost growth
(log-log, fitted slopes, setup apart, crossovers); stability sweeps; and, with ``against``, what
changed between two runs. Images are PNG files under ``report/img/`` linked relatively; plotly.js
is inlined once. Every string from the run goes through Jinja's autoescape (or ``html.escape``
for plotly labels, ``md_escape`` for Markdown).
"""
from __future__ import annotations

import hashlib
import html
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from . import analysis, figures, imaging
from .rundir import Run, gate_details, gate_status, load_arrays, load_run, visibility_ref_path

DEFAULT_TARGET_PSNR = 30.0
FLOAT_PRECISION_DB = 90.0  # above this PSNR the difference is float32 round-off, not algorithm
REGIONS = ("background", "boundary", "mirror", "textured", "shadow")
REGION_COLOURS = {"background": (60, 60, 60), "boundary": (230, 60, 60), "mirror": (80, 160, 240),
                  "textured": (60, 190, 90), "shadow": (150, 80, 210)}


# ------------------------------------------------------------------------------ formatting
def _num(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else (v if math.isinf(v) else None)


def text(v) -> str:
    """A text field from the results ('' for None / NaN)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return str(v)


def fmt_ms(v) -> str:
    v = _num(v)
    if v is None:
        return "–"
    return f"{v:.3g} s" if v >= 1 else f"{v * 1e3:.3g} ms"


def fmt(v, spec=".3g", unit="") -> str:
    v = _num(v)
    if v is None:
        return "–"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:{spec}}{unit}"


def fmt_x(v) -> str:
    v = _num(v)
    return "–" if v is None else f"×{v:.3g}"


def fmt_pct(v) -> str:
    v = _num(v)
    return "–" if v is None else f"{100 * v:.0f}%"


def md_escape(text) -> str:
    """Markdown-safe text: HTML-escaped, table pipes and emphasis characters backslashed."""
    s = html.escape(str(text), quote=False)
    for ch in "\\`*_[]|#":
        s = s.replace(ch, "\\" + ch)
    return s.replace("\n", " ")


# ------------------------------------------------------------------------------ images
class ImageWriter:
    """Writes PNGs under report/img with names made from counters (never from run text)."""

    def __init__(self, root: Path):
        self.root = root
        self.dir = root / "img"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.n = 0

    def png(self, img: np.ndarray, tag: str) -> str:
        self.n += 1
        name = f"{self.n:04d}-{tag}.png"
        imaging.save_png(self.dir / name, img)
        return f"img/{name}"

    def raw(self, data: bytes, tag: str) -> str:
        self.n += 1
        name = f"{self.n:04d}-{tag}.png"
        (self.dir / name).write_bytes(data)
        return f"img/{name}"


def _mask_picture(masks: dict) -> np.ndarray | None:
    if not masks:
        return None
    m0 = next(iter(masks.values()))
    img = np.full((*m0.shape, 3), 235, dtype=np.uint8)  # plain lit surface: light grey
    for name in ("textured", "mirror", "shadow", "boundary", "background"):  # later ones on top
        if name in masks:
            img[masks[name]] = REGION_COLOURS[name]
    return img


def _scene_for(row) -> tuple[object | None, str]:
    try:
        from .preview import scene_from_row

        return scene_from_row(row.get("generator"), row.get("scene_params")), ""
    except Exception as exc:
        return None, f"{type(exc).__name__}: {exc}"


def _region_masks(vis: dict, scene) -> tuple[dict, dict]:
    try:
        from rastray.harness.regions import region_masks
        from rastray.impls.base import Frame

        f = Frame(**{k: vis[k] for k in ("rgb", "depth", "normal", "prim_id") if k in vis})
        return region_masks(f, scene)
    except Exception as exc:
        return {}, {"all": f"{type(exc).__name__}: {exc}"}


# ------------------------------------------------------------------------------ sections
def _metric(row, names) -> float | None:
    for n in names:
        if n in row and _num(row[n]) is not None:
            return _num(row[n])
    return None


def _overview(run: Run, status: pd.Series, anchors: dict) -> pd.DataFrame:
    r = run.results
    sp, versus = analysis.speedups(r, with_names=True)
    df = pd.DataFrame({
        "cell_id": r["cell_id"], "scene": r["scene"].astype(str), "impl": r["impl"].astype(str),
        "settings": r["settings_label"], "render_s": r.get("render_s"),
        "speedup": sp, "versus": versus, "psnr": r.get("psnr"), "flip": r.get("flip"), "ssim": r.get("ssim"),
        "status": status, "error": r["error"],
    })
    roles = analysis.renderer_roles(r)
    df["origin"] = [roles.get(i, ("", "ours"))[1] for i in df["impl"]]
    df["family"] = [roles.get(i, ("", "ours"))[0] for i in df["impl"]]
    df["is_default"] = (df["settings"].astype(str) == "default")
    # defaults first (the answer), every sweep point after them (folded on the page)
    df = df.assign(_o=(~df["is_default"]).astype(int)).sort_values(["_o"], kind="stable").drop(columns="_o")
    df["anchor"] = [anchors.get(s, "") for s in df["scene"]]
    details = gate_details(run)
    df["gates"] = [details.get(c, []) for c in df["cell_id"]]
    return df


def _field(run: Run, anchors: dict) -> dict:
    """The first screen: per scene the fastest raytracer and rasterizer at default settings and
    what rasterization costs in quality; then our renderers' time against the field's."""
    verdicts = analysis.field_verdicts(run.results)
    scenes = []
    for v in verdicts:
        def cell(item):
            if not item:
                return {"impl": "–", "time": "–", "psnr": "–", "flip": "–", "origin": ""}
            return {"impl": item["impl"], "time": fmt_ms(item["render_s"]), "psnr": fmt(item["psnr"], ".1f"),
                    "flip": fmt(item["flip"], ".3f"), "origin": item["origin"]}
        scenes.append({"scene": v["scene"], "anchor": anchors.get(v["scene"], ""), "sentence": v["sentence"],
                       "rt": cell(v["raytracer"]), "ra": cell(v["rasterizer"]), "speedup": fmt_x(v["speedup"])})
    ours = {}
    for v in verdicts:
        for o in v["ours"]:
            ours.setdefault(o["impl"], {"impl": o["impl"], "family": o["family"], "cells": {}})
            ours[o["impl"]]["cells"][v["scene"]] = {
                "ratio": fmt(o["ratio"], ".2f") + "x" if o["ratio"] is not None else "–",
                "slower": o["ratio"] is not None and o["ratio"] > 1.0,
                "peer": o["peer"] or "no peer ran", "time": fmt_ms(o["render_s"]),
                "peer_time": fmt_ms(o["peer_s"])}
    roles = analysis.renderer_roles(run.results)
    peers = sorted(i for i, (_, o) in roles.items() if o == "peer")
    refs = sorted(i for i, (_, o) in roles.items() if o == "reference")
    return {"scenes": scenes, "ours": list(ours.values()), "scene_names": [v["scene"] for v in verdicts],
            "peers": peers, "references": refs}


def _cell_images(run: Run, w: ImageWriter, rows: pd.DataFrame, ref_rgb, ref_path=None) -> tuple[list, str | None]:
    """One grid column per renderer's baseline cell: frame, |error| heatmap, FLIP map (the map
    the run stored with the frame when the cell was measured against this same reference, else
    computed here)."""
    cols = []
    errs = {}
    frames = {}
    stored_flip = {}
    for _, row in rows.iterrows():
        arr = load_arrays(run.resolve(row.get("frame_path"), "frames"))
        rgb = arr.get("rgb")
        frames[row["cell_id"]] = rgb
        if ref_path is not None and row.get("ref_path") == ref_path and arr.get("map_flip") is not None:
            stored_flip[row["cell_id"]] = arr["map_flip"]
        if rgb is not None and ref_rgb is not None and rgb.shape == ref_rgb.shape:
            errs[row["cell_id"]] = imaging.abs_error(ref_rgb, rgb)
    # one scale for every heatmap of the scene: the largest of the renderers' 99th percentiles
    # over their non-zero error pixels (most pixels are often exact, which would crush the scale)
    tops = [float(np.percentile(e[e > 0], 99)) for e in errs.values() if np.any(e > 0)]
    vmax = max(tops) if tops else 1e-3
    bar = w.raw(imaging.colorbar_png(vmax, "|error| (linear radiance, channel mean)"), "colorbar") if errs else None
    for _, row in rows.iterrows():
        c = {"impl": row["impl"], "settings": row["settings_label"], "status": row["status"],
             "rgb": None, "err": None, "flip": None, "note": ""}
        rgb = frames.get(row["cell_id"])
        if rgb is None:
            c["note"] = "no frame stored"
        else:
            c["rgb"] = w.png(imaging.tonemap(rgb), "frame")
            if row["cell_id"] in errs:
                c["err"] = w.png(imaging.heatmap(errs[row["cell_id"]], vmax), "abserr")
                try:
                    fm, mean = imaging.flip_map(ref_rgb, rgb, emap=stored_flip.get(row["cell_id"]))
                    c["flip"] = w.png(fm, "flip")
                    c["flip_mean"] = mean
                except Exception as exc:
                    c["note"] = f"FLIP map unavailable: {type(exc).__name__}: {exc}"
            else:
                c["note"] = "no reference of the same size"
        cols.append(c)
    return cols, bar


def _region_section(rows: pd.DataFrame, pixels: int) -> dict:
    """Per-region numbers of each renderer's baseline cell, and the sentences that say where the
    worse renderer loses."""
    present = [r for r in REGIONS if f"px@{r}" in rows.columns
               and (pd.to_numeric(rows[f"px@{r}"], errors="coerce") > 0).any()]
    if not present or "rmse" not in rows:
        return {"regions": [], "tables": [], "sentences": []}
    tables = []
    for _, row in rows.iterrows():
        t = analysis.region_table(row, present, pixels=pixels)
        tables.append({"impl": row["impl"], "rows": t.to_dict("records")})
    sentences = []
    order = [r for r in present if r != "background"] + (["background"] if "background" in present else [])
    q = pd.to_numeric(rows.get("psnr"), errors="coerce")
    finite = rows[np.isfinite(q)].assign(_q=q[np.isfinite(q)]).sort_values("_q", ascending=False)

    def where(shares: dict) -> str:
        top = sorted(shares.items(), key=lambda kv: -kv[1])
        return ", ".join(f"{fmt_pct(v)} of it in {k} pixels" for k, v in top[:2] if v > 0.05)

    if len(finite) >= 2:
        best = finite.iloc[0]
        for _, worse in finite.iloc[1:].iterrows():
            if worse["_q"] >= FLOAT_PRECISION_DB:
                continue
            sp = analysis.excess_split(worse, best, order, pixels=pixels)
            if sp["db"] > 0:
                w_ = where(sp["shares"])
                sentences.append(f"{worse['impl']} loses {sp['db']:.1f} dB against {best['impl']}"
                                 + (f", {w_}" if w_ else "") + ".")
    for _, row in finite.iterrows():  # where each renderer's own error sits
        if row["_q"] >= FLOAT_PRECISION_DB:
            sentences.append(f"{row['impl']} matches the reference to float precision "
                             f"(PSNR {row['_q']:.0f} dB).")
            continue
        t = analysis.region_table(row, order, pixels=pixels)
        shares = dict(zip(t["region"], t["error_share"]))
        w_ = where({k: v for k, v in shares.items() if np.isfinite(v)})
        if w_:
            sentences.append(f"{row['impl']} has PSNR {row['_q']:.1f} dB; "
                             f"{w_.replace('of it', 'of its squared error', 1)}.")
    return {"regions": present, "tables": tables, "sentences": sentences}


def _reference_notes(rows: pd.DataFrame) -> list[str]:
    """What the reference's self-check says about the scene (issue 10.1): beyond float32 in
    absolute coordinates, or not to be trusted at all."""
    notes = []
    agr = pd.to_numeric(rows.get("ref_abs_agreement", pd.Series(dtype=float)), errors="coerce").dropna()
    if len(agr) and agr.min() < 0.999:
        notes.append(f"beyond float32 in absolute coordinates: the reference's absolute-frame render "
                     f"agrees on only {agr.min():.1%} of pixels with its camera-relative one, so a "
                     f"renderer working in absolute float32 fails here, as Mitsuba did")
    trusted = rows.get("ref_trusted", pd.Series(dtype=object))
    bad = [str(r) for t, r in zip(trusted, rows.get("ref_untrusted_reason", pd.Series([""] * len(trusted))))
           if str(t).lower() in ("false", "0", "0.0")]
    if bad:
        notes.append(f"the reference cannot be trusted ({bad[0]}): the gate treats these cells as "
                     f"unusable input")
    return notes


def _scene_sections(run: Run, w: ImageWriter, status: pd.Series, anchors: dict, target: float,
                    colours: dict, previews: dict) -> list[dict]:
    r = run.results.assign(_status=status.values)
    out = []
    for scene, rows in r.groupby("scene", sort=False):
        first = rows.iloc[0]
        pixels = int(_num(first.get("pixels")) or 0) or int((_num(first.get("width")) or 0) * (_num(first.get("height")) or 0))
        sec = {"name": scene, "anchor": anchors[scene], "key": text(first.get("scene_key")),
               "generator": text(first.get("generator")), "params": text(first.get("scene_params")),
               "description": text(first.get("scene_description")),
               "features": [f for f in text(first.get("features")).split(",") if f],
               "size": f"{fmt(first.get('width'), '.0f')}×{fmt(first.get('height'), '.0f')} px, "
                       f"{fmt(first.get('num_triangles'), '.0f')} triangles, "
                       f"{fmt(first.get('num_spheres'), '.0f')} spheres, {fmt(first.get('num_lights'), '.0f')} lights",
               "preview": previews.get(scene, {}), "cells": [], "reference_notes": _reference_notes(rows)}
        for _, row in rows.iterrows():
            sec["cells"].append({"impl": row["impl"], "settings": row["settings_label"],
                                 "status": row["_status"], "error": row.get("error") or "",
                                 "render": fmt_ms(row.get("render_s")), "setup": fmt_ms(row.get("setup_s")),
                                 "compile": fmt_ms(row.get("compile_s")), "build": fmt_ms(row.get("build_s")),
                                 "psnr": fmt(row.get("psnr"), ".2f"), "flip": fmt(row.get("flip"), ".4f"),
                                 "ssim": fmt(row.get("ssim"), ".4f")})
        base = analysis.baseline_rows(rows.drop(columns="_status")).copy()
        base["status"] = [rows.loc[i, "_status"] for i in base.index]
        # the reference: the image one the metrics used, else the visibility one
        ref_row = base[base.get("ref_path", pd.Series(dtype=object)).notna()] if "ref_path" in base else base.iloc[0:0]
        ref = load_arrays(run.resolve(ref_row.iloc[0]["ref_path"], "refs")) if len(ref_row) else {}
        sec["ref_mode"] = ref_row.iloc[0].get("ref_mode", "") if len(ref_row) else ""
        vis = load_arrays(visibility_ref_path(run, first.get("scene_key", ""))) or ref
        sec["ref_img"] = w.png(imaging.tonemap(ref["rgb"]), "ref") if ref.get("rgb") is not None else None
        sc, why = _scene_for(first)
        shape = next((a.shape[:2] for a in (vis.get("prim_id"), vis.get("depth")) if a is not None), None)
        if sc is not None and shape is not None and (sc.camera.height, sc.camera.width) != tuple(shape):
            sc, why = None, (f"rebuilt at {sc.camera.width}x{sc.camera.height}, the reference is "
                             f"{shape[1]}x{shape[0]}: scene-based regions left out")
        # the masks the run stored (computed once per scene, the same the metrics used); a run
        # that stored none (older runs) gets them computed here
        masks, notes = run.regions(first.get("scene_key", ""))
        if not masks and vis.get("prim_id") is not None:
            masks, notes = _region_masks(vis, sc)
        pic = _mask_picture(masks)
        sec["mask_img"] = w.png(pic, "regions") if pic is not None else None
        sec["mask_legend"] = [(k, "#%02x%02x%02x" % REGION_COLOURS[k], int(masks[k].sum()))
                              for k in REGIONS if k in masks and masks[k].any()]
        sec["mask_notes"] = ([f"{k}: {v}" for k, v in sorted(notes.items())] + ([f"scene: {why}"] if why else [])
                             if masks else [])
        sec["grid"], sec["colorbar"] = (_cell_images(run, w, base, ref.get("rgb"),
                                                     ref_row.iloc[0]["ref_path"] if len(ref_row) else None)
                                        if len(base) else ([], None))
        sec["has_images"] = bool(sec["ref_img"] or sec["mask_img"] or any(c["rgb"] for c in sec["grid"]))
        sec["regions"] = _region_section(base, pixels) if len(base) else {"regions": [], "tables": [], "sentences": []}
        # the trade: every settings point of every renderer
        ok = rows[(rows["_status"].isin(["ok", "pass", "warn", "fail"])) &
                  pd.to_numeric(rows.get("render_s"), errors="coerce").notna()] if "render_s" in rows else rows.iloc[0:0]
        sec["trade"] = None
        sec["cheapest"] = []
        if "psnr" in ok and ok["psnr"].notna().any():
            fig = figures.trade_figure(ok, title=f"{scene}: error against time", target=target, colours=colours)
            sec["trade"] = figures.to_div(fig, f"trade-{anchors[scene]}")
            best = analysis.cheapest_reaching(ok, quality="psnr", target=target)
            reached = set(best["impl"])
            for _, b in best.iterrows():
                sec["cheapest"].append({"impl": b["impl"], "settings": b["settings_label"],
                                        "time": fmt_ms(b["render_s"]), "psnr": fmt(b["psnr"], ".2f")})
            for impl in sorted(set(ok["impl"]) - reached):
                top = pd.to_numeric(ok[ok["impl"] == impl]["psnr"], errors="coerce").max()
                sec["cheapest"].append({"impl": impl, "settings": "never reaches the target",
                                        "time": "–", "psnr": f"best {fmt(top, '.2f')}"})
        out.append(sec)
    return out


def _growth(run: Run, colours: dict) -> list[dict]:
    out = []
    for axis, hold, label in (("num_triangles", "pixels", "triangle count"),
                              ("pixels", "num_triangles", "pixel count")):
        d = analysis.growth_series(run.results, axis, hold=hold)
        item = {"axis": label, "div": None, "fits": [], "cross": [], "note": ""}
        if d.empty:
            item["note"] = (f"this run has no series of scenes that differ only in {label} (one generator "
                            f"at one fixed {hold.replace('num_', '')}, two or more values needed)")
        else:
            fig, fits, cross = figures.growth_figure(d, axis=axis, title=f"time against {label}", colours=colours)
            item["div"] = figures.to_div(fig, f"growth-{axis}")
            item["fits"] = [{"impl": k, "slope": fmt(v.slope, ".2f") if v else "–",
                             "r2": fmt(v.r2, ".3f") if v else "–", "n": v.n if v else len(d[d["impl"] == k])}
                            for k, v in sorted(fits.items())]
            item["cross"] = [f"{a} and {b} cross at {x:.3g} {label.split()[0]}s" for a, b, x in cross]
            if not cross and len([f for f in fits.values() if f]) >= 2:
                item["cross"] = ["no crossover inside the measured range"]
            item["hold"] = ((f"{hold.replace('num_', '')} = {fmt(d[hold].iloc[0], '.0f')}" if hold in d else "")
                            + (f", generator {d['generator'].iloc[0]}" if "generator" in d else ""))
        out.append(item)
    return out


def _stability(run: Run, colours: dict) -> list[dict]:
    st = run.stability
    need = {"sweep", "param_value", "error_value"}
    if st.empty or not need <= set(st.columns):
        return []
    out = []
    for sweep, g in st.groupby("sweep", sort=False):
        fig, breaks = figures.stability_figure(g, title=f"stability: {sweep}", colours=colours)
        broken_impls = {k.split(" ")[0] for k, _ in breaks}
        out.append({"sweep": sweep, "div": figures.to_div(fig, f"stab-{len(out)}"),
                    "param": g["param"].iloc[0] if "param" in g else "",
                    "breaks": [f"{k} breaks at {v:g}" for k, v in breaks],
                    "break_rows": [(k, f"{v:g}") for k, v in breaks],
                    "never": sorted(set(g["impl"].astype(str)) - broken_impls) if "impl" in g else [],
                    "notes": sorted({f"{r['impl']}: {r['status']}: {r.get('message', '')}"[:200]
                                     for r in g.to_dict("records")
                                     if str(r.get("status", "ok")) not in ("ok", "nan", "None")})})
    return out


def _compare(run: Run, other: Run) -> dict:
    same_host = run.host_key() == other.host_key()
    d = analysis.compare_runs(run.results[run.results["status"] == "ok"],
                              other.results[other.results["status"] == "ok"], same_host=same_host)
    if len(d):  # the biggest changes first: time (log ratio), then quality
        key = np.abs(np.log(pd.to_numeric(d["time_ratio"], errors="coerce").astype(float)))
        qkey = np.abs(pd.to_numeric(d["quality_delta"], errors="coerce").astype(float))
        d = d.assign(_k=key.fillna(0), _q=qkey.fillna(0)).sort_values(["_k", "_q"], ascending=False,
                                                                      kind="stable")
    counts = {k: int(v) for k, v in d["time_verdict"].value_counts().items()} if len(d) else {}
    qcounts = {k: int(v) for k, v in d["quality_verdict"].value_counts().items()} if len(d) else {}
    rows = [{"scene": x["scene"], "impl": x["impl"], "settings": x["settings_label"],
             "t_new": fmt_ms(x["time_new"]), "t_old": fmt_ms(x["time_old"]),
             "ratio": fmt(x["time_ratio"], ".3f"), "spread": fmt_pct(x["time_spread"]),
             "verdict": x["time_verdict"], "q_new": fmt(x.get("quality_new"), ".2f"),
             "q_old": fmt(x.get("quality_old"), ".2f"), "q_delta": fmt(x.get("quality_delta"), "+.2f"),
             "q_verdict": x["quality_verdict"]} for _, x in d.iterrows()]
    only_new = sorted(set(run.results["cell_id"]) - set(other.results["cell_id"]))
    only_old = sorted(set(other.results["cell_id"]) - set(run.results["cell_id"]))
    return {"other": str(other.path), "same_host": same_host, "rows": rows, "counts": counts,
            "qcounts": qcounts, "only_new": len(only_new), "only_old": len(only_old)}


def _machine(manifest: dict) -> dict:
    host = manifest.get("host") or {}
    versions = manifest.get("versions") or {}
    cmd = manifest.get("command")
    cmd = " ".join(map(str, cmd)) if isinstance(cmd, (list, tuple)) else (cmd or "")
    e = manifest.get("env") or {}
    git = manifest.get("git") or {}
    rest = {k: v for k, v in manifest.items() if k not in ("host", "versions", "command", "env", "git")}
    return {"host": host if isinstance(host, dict) else {"host": host},
            "versions": versions if isinstance(versions, dict) else {"versions": versions},
            "command": cmd, "env": e if isinstance(e, dict) else {"env": e},
            "git": git if isinstance(git, dict) else {"git": git},
            "rest": {k: (json.dumps(v, default=str) if isinstance(v, (dict, list)) else v) for k, v in rest.items()}}


def _previews(run: Run, w: ImageWriter, *, enabled: bool) -> dict:
    firsts = run.results.groupby("scene", sort=False).head(1)
    if not enabled:
        return {s: {"ok": False, "reason": "previews disabled (--no-preview)"} for s in firsts["scene"]}
    from .preview import render_previews

    jobs, names = [], []
    for _, row in firsts.iterrows():
        w.n += 1
        rel = f"img/{w.n:04d}-preview.png"
        gen = row.get("generator")
        jobs.append({"generator": None if gen is None or (isinstance(gen, float) and np.isnan(gen)) else str(gen),
                     "scene_params": row.get("scene_params") if isinstance(row.get("scene_params"), str) else "{}",
                     "path": str(w.root / rel), "size": [480, 360],
                     "scene_key": row.get("scene_key") if isinstance(row.get("scene_key"), str) else ""})
        names.append((row["scene"], rel))
    res = render_previews(jobs)
    out = {}
    for (scene, rel), rr in zip(names, res):
        ok = bool(rr.get("ok")) and (w.root / rel).is_file()
        out[scene] = {"ok": ok, "src": rel if ok else None,
                      "reason": "" if ok else (rr.get("reason") or "no image written")}
    return out


def _anchor(scene: str, i: int) -> str:
    return f"scene-{i}-{hashlib.sha1(scene.encode()).hexdigest()[:6]}"


def _jinja():
    import jinja2

    envj = jinja2.Environment(loader=jinja2.FileSystemLoader(str(Path(__file__).parent / "templates")),
                              autoescape=jinja2.select_autoescape(["html", "j2"], default=True),
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    envj.filters.update(ms=fmt_ms, num=fmt, x=fmt_x, pct=fmt_pct)
    return envj


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def build_report(run_dir, *, out=None, against=None, target_psnr: float = DEFAULT_TARGET_PSNR,
                 previews: bool = True) -> Path:
    """Write the report of ``run_dir`` (into ``out``, default RUN_DIR/report) and return the path
    of index.html; report/summary.md is written beside it. ``against`` is a second run directory
    to compare with (this run is the new one)."""
    run = load_run(run_dir)
    other = load_run(against) if against is not None else None
    out = Path(out) if out is not None else run.path / "report"
    out.mkdir(parents=True, exist_ok=True)
    if (out / "img").is_dir():
        shutil.rmtree(out / "img")
    w = ImageWriter(out)
    status = gate_status(run)
    scenes = list(dict.fromkeys(run.results["scene"].astype(str)))
    anchors = {s: _anchor(s, i) for i, s in enumerate(scenes)}
    colours = figures.colour_of(run.results["impl"].astype(str))
    overview = _overview(run, status, anchors)
    prev = _previews(run, w, enabled=previews)
    sections = _scene_sections(run, w, status, anchors, target_psnr, colours, prev)
    growth = _growth(run, colours)
    stability = _stability(run, colours)
    compare = _compare(run, other) if other is not None else None
    counts = overview["status"].value_counts().to_dict()
    field = _field(run, anchors)
    ctx = {"run": run.name, "run_path": str(run.path), "manifest": run.manifest, "machine": _machine(run.manifest),
           "suite": run.manifest.get("suite", ""), "overview": overview.to_dict("records"),
           "counts": counts, "sections": sections, "growth": growth, "stability": stability,
           "compare": compare, "target": target_psnr, "has_gates": not run.gates.empty,
           "field": field,
           "plotly_js": figures.plotly_js(), "regions_doc": REGION_COLOURS}
    page = _jinja().get_template("report.html.j2").render(**ctx)
    _write(out / "index.html", page)
    _write(out / "summary.md", summary_markdown(run, overview, sections, growth, stability, compare, target_psnr))
    return out / "index.html"


def summary_markdown(run: Run, overview: pd.DataFrame, sections, growth, stability, compare, target) -> str:
    m = run.manifest
    host = m.get("host") or {}
    lines = [f"# rastray report: {md_escape(run.name)}", ""]
    if m:
        lines += [f"Suite **{md_escape(m.get('suite', '?'))}** on {md_escape(host.get('cpu', '?') if isinstance(host, dict) else host)}"
                  f" ({md_escape(host.get('cores', '?') if isinstance(host, dict) else '?')} cores); "
                  f"started {md_escape(m.get('started', '?'))}.", ""]
    lines += ["| scene | renderer | settings | warm time | speed-up | PSNR | FLIP | SSIM | status |",
              "|---|---|---|---:|---:|---:|---:|---:|---|"]
    for _, r in overview.iterrows():
        st = r["status"] + (f": {r['error'][:80]}" if r["status"] in ("error", "timeout", "unsupported", "unavailable") and r["error"] else "")
        lines.append(f"| {md_escape(r['scene'])} | {md_escape(r['impl'])} | {md_escape(r['settings'])} | "
                     f"{fmt_ms(r['render_s'])} | {fmt_x(r['speedup'])} | {fmt(r['psnr'], '.2f')} | "
                     f"{fmt(r['flip'], '.4f')} | {fmt(r['ssim'], '.4f')} | {md_escape(st)} |")
    said = [(sec["name"], s) for sec in sections for s in sec["regions"]["sentences"]]
    if said:
        lines += ["", "## Where the error is", ""] + [f"- {md_escape(n)}: {md_escape(s)}" for n, s in said]
    cheap = [(sec["name"], c) for sec in sections for c in sec["cheapest"]]
    if cheap:
        lines += ["", f"## Cheapest setting reaching PSNR {target:g} dB", ""]
        lines += [f"- {md_escape(n)} / {md_escape(c['impl'])}: {md_escape(c['settings'])} ({c['time']}, {c['psnr']})"
                  for n, c in cheap]
    if any(g["fits"] for g in growth):
        lines += ["", "## Cost growth (log-log slopes of warm frame time)", ""]
        for g in growth:
            for f in g["fits"]:
                lines.append(f"- {g['axis']}: {md_escape(f['impl'])} slope {f['slope']} (R² {f['r2']}, n={f['n']})")
            lines += [f"- {md_escape(c)}" for c in g["cross"]]
    if stability:
        lines += ["", "## Stability", ""]
        for s in stability:
            lines.append(f"- {md_escape(s['sweep'])}: " + ("; ".join(md_escape(b) for b in s["breaks"]) or "no breaking point")
                         + (f"; never breaks: {md_escape(', '.join(s['never']))}" if s["never"] else ""))
    if compare:
        lines += ["", f"## Against {md_escape(compare['other'])}", ""]
        if not compare["same_host"]:
            lines.append("Different hosts: timings are not compared.")
        lines.append("Time: " + (", ".join(f"{v} {md_escape(k)}" for k, v in compare["counts"].items()) or "no common cells"))
        lines.append("Quality: " + (", ".join(f"{v} {md_escape(k)}" for k, v in compare["qcounts"].items()) or "–"))
    return "\n".join(lines) + "\n"
