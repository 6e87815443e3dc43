"""The numbers behind the report's figures: pure functions over arrays and tables.

Pareto fronts, cheapest settings, log-log slope fits, crossovers, run-to-run comparisons and the
per-region split of an image error. Unit-tested on known inputs (tests/test_report.py); the
figures in ``rastray.reports.figures`` only draw what these return.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd


def pareto_front(cost, error) -> np.ndarray:
    """Mask of the points no other point dominates, minimising both ``cost`` and ``error``.

    A point is dominated when another is no worse in both and strictly better in one. Points with
    a non-finite coordinate are never on the front. Duplicates of a front point are all kept.
    """
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"pareto_front: cost {c.shape} and error {e.shape} must be equal 1-d shapes")
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(c.shape, dtype=bool)
    idx = np.flatnonzero(ok)
    for i in idx:
        no_worse = (c[idx] <= c[i]) & (e[idx] <= e[i])
        better = (c[idx] < c[i]) | (e[idx] < e[i])
        front[i] = not np.any(no_worse & better)
    return front


def cheapest_reaching(df: pd.DataFrame, *, quality: str, target: float, higher_is_better: bool = True,
                      cost: str = "render_s", by: str = "impl") -> pd.DataFrame:
    """Per ``by`` group, the cheapest row whose ``quality`` reaches ``target`` (one row per group
    that has one; groups that never reach it are absent)."""
    if df.empty or quality not in df or cost not in df:
        return df.iloc[0:0]
    q = pd.to_numeric(df[quality], errors="coerce")
    ok = (q >= target) if higher_is_better else (q <= target)
    ok &= pd.to_numeric(df[cost], errors="coerce").notna()
    hit = df[ok]
    if hit.empty:
        return hit
    return hit.loc[hit.groupby(by)[cost].idxmin()].sort_values(by)


@dataclass(frozen=True)
class Fit:
    """log10(y) = intercept + slope * log10(x), least squares."""

    slope: float
    intercept: float
    n: int
    r2: float
    xmin: float
    xmax: float

    def __call__(self, x):
        return 10.0 ** (self.intercept + self.slope * np.log10(np.asarray(x, dtype=np.float64)))


def fit_loglog(x, y) -> Fit | None:
    """Power-law fit y ~ a x^slope over positive finite points; None with fewer than two distinct
    x values."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = x[ok], y[ok]
    if len(np.unique(x)) < 2:
        return None
    lx, ly = np.log10(x), np.log10(y)
    slope, intercept = np.polyfit(lx, ly, 1)
    pred = intercept + slope * lx
    ss_res = float(np.sum((ly - pred) ** 2))
    ss_tot = float(np.sum((ly - ly.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return Fit(float(slope), float(intercept), int(len(x)), r2, float(x.min()), float(x.max()))


def crossover(a: Fit, b: Fit, *, extrapolate: float = 1.0) -> float | None:
    """The x where the fitted costs of ``a`` and ``b`` are equal, if it lies inside the range both
    fits cover (widened by the factor ``extrapolate`` on each side); else None."""
    if a is None or b is None or math.isclose(a.slope, b.slope, abs_tol=1e-12):
        return None
    lx = (b.intercept - a.intercept) / (a.slope - b.slope)
    x = 10.0 ** lx
    lo = max(a.xmin, b.xmin) / extrapolate
    hi = min(a.xmax, b.xmax) * extrapolate
    return float(x) if lo <= x <= hi else None


def relative_spread(median, iqr) -> float:
    """Run-to-run spread of one timing as a fraction of its median (IQR / median), NaN if unknown."""
    try:
        m, q = float(median), float(iqr)
    except (TypeError, ValueError):
        return float("nan")
    return q / m if m > 0 and np.isfinite(q) else float("nan")


def compare_runs(new: pd.DataFrame, old: pd.DataFrame, *, same_host: bool = True,
                 min_spread: float = 0.05, quality: str = "psnr", quality_tol: float = 0.1) -> pd.DataFrame:
    """Cells present in both runs, matched on ``cell_id``: time ratio (new / old, < 1 = faster),
    quality change, and whether each change exceeds the run-to-run spread.

    A time change is significant when |log(ratio)| exceeds log(1 + s), s the larger relative IQR
    of the two runs (at least ``min_spread``). Across hosts times are not compared (DESIGN.md).
    """
    cols = ["cell_id", "scene", "impl", "settings_label", "render_s", "render_iqr_s", quality]
    a = new[[c for c in cols if c in new]].copy()
    b = old[[c for c in cols if c in old]].copy()
    m = a.merge(b, on="cell_id", suffixes=("", "_old"), how="inner")
    if m.empty:
        return pd.DataFrame(columns=["cell_id", "scene", "impl", "settings_label", "time_ratio",
                                     "time_spread", "time_verdict", "quality_delta", "quality_verdict"])
    t_new = pd.to_numeric(m.get("render_s"), errors="coerce")
    t_old = pd.to_numeric(m.get("render_s_old"), errors="coerce")
    ratio = t_new / t_old
    spread = []
    for tn, qn, to, qo in zip(t_new, m.get("render_iqr_s", [np.nan] * len(m)), t_old,
                              m.get("render_iqr_s_old", [np.nan] * len(m))):
        s = np.nanmax([relative_spread(tn, qn), relative_spread(to, qo), min_spread])
        spread.append(float(s))
    spread = np.asarray(spread)
    verdict = []
    for r, s in zip(ratio, spread):
        if not same_host:
            verdict.append("different host")
        elif not np.isfinite(r) or r <= 0:
            verdict.append("n/a")
        elif abs(math.log(r)) <= math.log1p(s):
            verdict.append("within spread")
        else:
            verdict.append("faster" if r < 1 else "slower")
    out = pd.DataFrame({"cell_id": m["cell_id"], "scene": m.get("scene"), "impl": m.get("impl"),
                        "settings_label": m.get("settings_label"),
                        "time_new": t_new, "time_old": t_old,
                        "time_ratio": ratio if same_host else np.nan, "time_spread": spread,
                        "time_verdict": verdict})
    if quality in m and f"{quality}_old" in m:
        qn = pd.to_numeric(m[quality], errors="coerce")
        qo = pd.to_numeric(m[f"{quality}_old"], errors="coerce")
        d = qn - qo
        out["quality_new"], out["quality_old"], out["quality_delta"] = qn, qo, d
        out["quality_verdict"] = ["n/a" if not np.isfinite(x) else "within spread" if abs(x) <= quality_tol
                                  else "better" if x > 0 else "worse" for x in d]
    else:
        out["quality_delta"] = np.nan
        out["quality_verdict"] = "n/a"
    return out.reset_index(drop=True)


def region_table(row, regions, *, pixels: int) -> pd.DataFrame:
    """Per region of one cell (from the ``rmse@R`` / ``px@R`` / ``psnr@R`` columns the harness
    writes): pixel share, PSNR inside it, and its share of the cell's total squared error
    (SE_R = rmse@R^2 px@R; regions may overlap, so shares need not sum to 1)."""
    total = _se(row.get("rmse"), pixels)
    out = []
    for r in regions:
        px = _f(row.get(f"px@{r}"))
        if not np.isfinite(px):
            continue
        se = _se(row.get(f"rmse@{r}"), px) if px > 0 else 0.0
        out.append({"region": r, "pixels": int(px), "pixel_share": px / pixels if pixels else np.nan,
                    "psnr": _f(row.get(f"psnr@{r}")), "sq_error": se,
                    "error_share": se / total if total > 0 else (0.0 if total == 0 else np.nan)})
    return pd.DataFrame(out, columns=["region", "pixels", "pixel_share", "psnr", "sq_error", "error_share"])


def excess_split(worse, better, regions, *, pixels: int) -> dict:
    """How far ``worse`` (a cell row) is below ``better`` and where its extra squared error sits:
    {'db': PSNR gap, 'shares': {region: share of (SE_worse - SE_better) inside it}}."""
    gap = _f(better.get("psnr")) - _f(worse.get("psnr"))
    extra = _se(worse.get("rmse"), pixels) - _se(better.get("rmse"), pixels)
    shares = {}
    for r in regions:
        px = _f(worse.get(f"px@{r}"))
        if not np.isfinite(px) or px <= 0 or extra <= 0:
            continue
        d = _se(worse.get(f"rmse@{r}"), px) - _se(better.get(f"rmse@{r}"), px)
        if np.isfinite(d):
            shares[r] = d / extra
    return {"db": gap, "shares": shares}


def _f(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _se(rmse, n) -> float:
    """Sum over ``n`` pixels of the per-pixel (channel-mean) squared error, from an RMSE."""
    return _f(rmse) ** 2 * _f(n)


def baseline_rows(results: pd.DataFrame) -> pd.DataFrame:
    """One row per (scene, impl): the default-settings cell when there is one, else the first
    settings point in label order. Only cells that finished (status ok)."""
    ok = results[results["status"].astype(str) == "ok"]
    if ok.empty:
        return ok
    ok = ok.assign(_d=(ok["settings_label"] != "default").astype(int)).sort_values(
        ["scene", "impl", "_d", "settings_label"], kind="stable")
    return ok.groupby(["scene", "impl"], sort=False).head(1).drop(columns="_d")


def speedups(results: pd.DataFrame, *, with_names: bool = False):
    """Per cell: warm time of the fastest *other* renderer's baseline cell in the same scene
    divided by this cell's warm time (> 1: this cell is faster). NaN when there is no other.
    With ``with_names`` also the name of that other renderer per cell."""
    base = baseline_rows(results)
    out = pd.Series(np.nan, index=results.index, dtype=float)
    names = pd.Series("", index=results.index, dtype=object)
    others = {}
    # speed is compared within one host only (a Dask run may time cells on several)
    bhost = base["host"] if "host" in base else pd.Series("", index=base.index)
    rhost = results["host"] if "host" in results else pd.Series("", index=results.index)
    for (scene, impl, host), t in zip(zip(base["scene"], base["impl"], bhost), base["render_s"]):
        others.setdefault((scene, host), []).append((impl, t))
    for i, (scene, impl, host, t) in enumerate(zip(results["scene"], results["impl"], rhost,
                                                   results.get("render_s"))):
        cand = [(ot, oi) for oi, ot in others.get((scene, host), []) if oi != impl and np.isfinite(ot) and ot > 0]
        if cand and t is not None and np.isfinite(t) and t > 0:
            best_t, best_i = min(cand)
            out.iloc[i] = best_t / t
            names.iloc[i] = best_i
    return (out, names) if with_names else out


def growth_series(results: pd.DataFrame, axis: str, *, hold: str) -> pd.DataFrame:
    """Baseline cells for a cost-growth plot along ``axis`` (``num_triangles`` or ``pixels``),
    holding ``hold`` fixed at the value whose group spans the most distinct ``axis`` values (so
    triangle scaling is not confounded by resolution, and vice versa). Empty when no group has
    two distinct values."""
    base = baseline_rows(results)
    if base.empty or axis not in base or "render_s" not in base:
        return base.iloc[0:0]
    base = base[pd.to_numeric(base[axis], errors="coerce") > 0]
    # a series: the same generator (when known) at one value of ``hold``
    keys = [k for k in ("generator", hold) if k in base]
    if not keys:
        groups = {None: base}
    else:
        groups = {k: g for k, g in base.groupby(keys if len(keys) > 1 else keys[0], dropna=False)}
    # inside a group, scenes whose other parameters differ (a terrain beside an icosphere series)
    # are separate series: split on every parameter that is not an axis parameter
    split = {}
    for k, g in groups.items():
        for sig, sub in _split_series(g, axis).items():
            split[(k, sig)] = sub
    groups = split
    best, best_n = None, 1
    for k, g in groups.items():
        n = g[axis].nunique()
        if n > best_n or (n == best_n and best is not None and len(g) > len(groups[best])):
            best, best_n = k, n
    if best_n < 2:
        return base.iloc[0:0]
    return groups[best].sort_values([axis, "impl"])


def _params(v) -> dict:
    import json

    if isinstance(v, dict):
        return v
    try:
        d = json.loads(v) if isinstance(v, str) and v.strip() else {}
    except ValueError:
        return {"_raw": str(v)}
    return d if isinstance(d, dict) else {"_raw": str(d)}


def _split_series(g: pd.DataFrame, axis: str) -> dict:
    """Rows of one (generator, held value) group split into series: an *axis parameter* is one
    that, changed alone between two scenes, changes ``axis``; the series signature is every
    other parameter."""
    if "scene_params" not in g:
        return {(): g}
    ps = [_params(v) for v in g["scene_params"]]
    # width and height change together in a resolution sweep: one parameter for this purpose
    ps = [{**{k: v for k, v in p.items() if k not in ("width", "height")},
           **({"_resolution": (p.get("width"), p.get("height"))} if "width" in p or "height" in p else {})}
          for p in ps]
    ax = pd.to_numeric(g[axis], errors="coerce").to_numpy()
    keys = sorted({k for p in ps for k in p})
    axis_keys = set()
    for k in keys:
        rest = [json_key({kk: vv for kk, vv in p.items() if kk != k}) for p in ps]
        for i in range(len(ps)):
            for j in range(i + 1, len(ps)):
                if rest[i] == rest[j] and ps[i].get(k) != ps[j].get(k) and ax[i] != ax[j]:
                    axis_keys.add(k)
    sig = [json_key({k: v for k, v in p.items() if k not in axis_keys}) for p in ps]
    out = {}
    for s_ in dict.fromkeys(sig):
        out[s_] = g[[x == s_ for x in sig]]
    return out


def json_key(d: dict) -> str:
    import json

    return json.dumps(d, sort_keys=True, default=str)


# ------------------------------------------------------------------------------ the field
FAMILIES = ("raytracing", "rasterization")


def renderer_roles(results: pd.DataFrame) -> dict[str, tuple[str, str]]:
    """impl -> (family, origin): the visibility algorithm ('raytracing' | 'rasterization') and who
    wrote it ('ours' | 'peer' | 'reference'). From the rows' ``impl_family`` / ``impl_origin``
    columns (the run stores the renderer's class attributes), else from the renderer registry."""
    out: dict[str, tuple[str, str]] = {}
    for impl in dict.fromkeys(results["impl"].astype(str)) if "impl" in results else []:
        rows = results[results["impl"].astype(str) == impl]
        fam = next((str(v) for v in rows.get("impl_family", pd.Series(dtype=object)) if isinstance(v, str) and v), "")
        org = next((str(v) for v in rows.get("impl_origin", pd.Series(dtype=object)) if isinstance(v, str) and v), "")
        if not fam or not org:
            try:
                from rastray.impls import base

                cls = base.get(impl)
                fam, org = fam or getattr(cls, "family", ""), org or getattr(cls, "origin", "ours")
            except Exception:
                org = org or "ours"
        out[impl] = (fam, org)
    return out


def _finite(v) -> float | None:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if not math.isnan(v) else None


def field_verdicts(results: pd.DataFrame) -> list[dict]:
    """Per scene, at default settings: the fastest raytracer and the fastest rasterizer (ours
    and the peers'; the reference's own loop is not a contender), the rasterization speed-up
    (raytracer time / rasterizer time), the quality each loses against the reference (PSNR, FLIP),
    and for each of our renderers its time as a ratio of the fastest peer of its family.

    Returns one dict per scene: ``scene``, ``raytracer`` / ``rasterizer`` (each None or a dict of
    impl, render_s, psnr, flip, origin), ``speedup``, ``ours`` (list of impl, family, render_s,
    peer, peer_s, ratio: > 1 means slower than the peer), ``sentence``."""
    roles = renderer_roles(results)
    base = baseline_rows(results)
    if base.empty:
        return []
    base = base[base["settings_label"].astype(str) == "default"] if "settings_label" in base else base
    out = []
    # one verdict per scene and host: speed is never compared across machines
    hosts = base["host"].astype(str) if "host" in base else pd.Series("", index=base.index)
    multi = hosts.nunique() > 1
    keyed = base.assign(_scene=base["scene"].astype(str) + ((" @ " + hosts) if multi else ""))
    for scene, rows in keyed.groupby("_scene", sort=False):
        best: dict[str, dict] = {}
        cand: dict[tuple[str, str], list] = {}
        for _, r in rows.iterrows():
            fam, org = roles.get(str(r["impl"]), ("", "ours"))
            t = _finite(r.get("render_s"))
            if fam not in FAMILIES or org == "reference" or t is None or t <= 0:
                continue
            item = {"impl": str(r["impl"]), "render_s": t, "psnr": _finite(r.get("psnr")),
                    "flip": _finite(r.get("flip")), "origin": org, "family": fam}
            cand.setdefault((fam, org), []).append(item)
            if fam not in best or t < best[fam]["render_s"]:
                best[fam] = item
        rt, ra = best.get("raytracing"), best.get("rasterization")
        speedup = rt["render_s"] / ra["render_s"] if rt and ra else None
        ours = []
        for fam in FAMILIES:
            peers = cand.get((fam, "peer"), [])
            peer = min(peers, key=lambda i: i["render_s"]) if peers else None
            for item in sorted(cand.get((fam, "ours"), []), key=lambda i: i["impl"]):
                ours.append({"impl": item["impl"], "family": fam, "render_s": item["render_s"],
                             "peer": peer["impl"] if peer else "", "peer_s": peer["render_s"] if peer else None,
                             "ratio": item["render_s"] / peer["render_s"] if peer else None})
        out.append({"scene": str(scene), "raytracer": rt, "rasterizer": ra, "speedup": speedup,
                    "ours": ours, "sentence": _verdict_sentence(str(scene), rt, ra, speedup)})
    return out


def _q(item) -> str:
    p, f = item.get("psnr"), item.get("flip")
    ps = "exact" if p is not None and math.isinf(p) else (f"{p:.1f} dB" if p is not None else "no PSNR")
    return ps + (f", FLIP {f:.3f}" if f is not None else "")


def _t(s: float) -> str:
    return f"{s:.3g} s" if s >= 1 else f"{s * 1e3:.3g} ms"


def _verdict_sentence(scene, rt, ra, speedup) -> str:
    if not rt and not ra:
        return f"{scene}: no renderer finished at default settings."
    if not rt or not ra:
        only = rt or ra
        return (f"{scene}: only {only['family']} finished at default settings: {only['impl']} in "
                f"{_t(only['render_s'])} ({_q(only)}).")
    faster = "faster" if speedup >= 1 else "slower"
    x = speedup if speedup >= 1 else 1 / speedup
    loss = ""
    if rt.get("psnr") is not None and ra.get("psnr") is not None:
        if math.isinf(rt["psnr"]) or math.isinf(ra["psnr"]):
            loss = "; same PSNR" if rt["psnr"] == ra["psnr"] else f"; PSNR {_q(ra)} against {_q(rt)}"
        else:
            d = rt["psnr"] - ra["psnr"]
            loss = (f"; it gives up {d:.1f} dB" if d > 0 else f"; it is {-d:.1f} dB closer to the reference"
                    if d < 0 else "; same PSNR")
        if rt.get("flip") is not None and ra.get("flip") is not None:
            loss += f" and {ra['flip'] - rt['flip']:+.3f} FLIP"
    xs = f"{x:.0f}" if x >= 10 else f"{x:.2g}"
    return (f"{scene}: rasterization ({ra['impl']}, {_t(ra['render_s'])}, {_q(ra)}) is {xs}x {faster} "
            f"than raytracing ({rt['impl']}, {_t(rt['render_s'])}, {_q(rt)}){loss}.")


def field_table(results: pd.DataFrame) -> pd.DataFrame:
    """Scene x renderer at default settings: warm median (ms), spread, family, origin, and the
    time as a ratio of the fastest *peer* of the same family on the same scene and host
    (``ratio`` > 1: slower than the field). The table ``rastray report --field`` prints."""
    roles = renderer_roles(results)
    base = baseline_rows(results)
    if base.empty:
        return pd.DataFrame(columns=["scene", "impl", "family", "origin", "render_ms", "iqr_ms",
                                     "fastest_peer", "ratio"])
    if "settings_label" in base:
        base = base[base["settings_label"].astype(str) == "default"]
    rows = []
    hosts = base["host"].astype(str) if "host" in base else pd.Series("", index=base.index)
    for (scene, host), g in base.assign(_h=hosts).groupby(["scene", "_h"], sort=False):
        items = []
        for _, r in g.iterrows():
            fam, org = roles.get(str(r["impl"]), ("", "ours"))
            t = _finite(r.get("render_s"))
            items.append((str(r["impl"]), fam, org, t, _finite(r.get("render_iqr_s"))))
        for impl, fam, org, t, iqr in items:
            peers = [(pt, pi) for pi, pf, po, pt, _ in items
                     if pf == fam and po == "peer" and pi != impl and pt]
            best = min(peers) if peers else None
            rows.append({"scene": str(scene), "host": host, "impl": impl, "family": fam, "origin": org,
                         "render_ms": t * 1e3 if t else None, "iqr_ms": iqr * 1e3 if iqr is not None else None,
                         "fastest_peer": best[1] if best else "",
                         "ratio": (t / best[0]) if (best and t) else None})
    df = pd.DataFrame(rows)
    if df["host"].nunique() <= 1:
        df = df.drop(columns="host")
    return df


def format_field_table(df: pd.DataFrame) -> str:
    """The field table as aligned text (one line per scene x renderer)."""
    if df.empty:
        return "no cell finished at default settings"
    lines = []
    cols = [c for c in ("scene", "host", "impl", "family", "origin") if c in df]
    # columns as wide as their longest value: scene names must stay whole (icosphere-n_triangles1000
    # and ...10000 differ only at the end)
    width = {c: max([len(c)] + [len(str(v)) for v in df[c]]) for c in cols}
    head = " ".join(f"{c:<{width[c]}}" for c in cols) + f" {'median ms':>10} {'IQR ms':>8}  ratio to fastest peer"
    lines.append(head)
    for _, r in df.iterrows():
        ratio = f"{r['ratio']:.2f}x vs {r['fastest_peer']}" if r["ratio"] is not None and not pd.isna(r["ratio"]) else "-"
        ms = f"{r['render_ms']:.2f}" if r["render_ms"] is not None and not pd.isna(r["render_ms"]) else "-"
        iq = f"{r['iqr_ms']:.2f}" if r["iqr_ms"] is not None and not pd.isna(r["iqr_ms"]) else "-"
        lines.append(" ".join(f"{str(r[c]):<{width[c]}}" for c in cols) + f" {ms:>10} {iq:>8}  {ratio}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ run overhead
#: where a cell's wall time goes, in the order the breakdown prints it: (column, label)
OVERHEAD_PARTS = (
    ("render_timed_total_s", "timed rendering (the rounds the medians come from)"),
    ("render_warmup_total_s", "warm-up renders"),
    ("setup_s", "renderer setup() (compiles, BVH builds, uploads)"),
    ("metrics_s", "metrics against the references"),
)


def overhead(results: pd.DataFrame, manifest: dict | None = None) -> dict:
    """Where a run's time went (issue 13's harness-overhead budget): the run's wall time, the
    cells' own wall time (the executor's, from the job's start to its result) split into timed
    rendering, warm-up, setup, metrics and the rest (scene build, the frame's transfer, loop
    calibration), and outside it the per-cell calibration and the client's frame writing.
    ``timed_share`` is timed rendering over the cells' wall time."""
    r = results
    if "status" in r:
        r = r[r["status"].astype(str) == "ok"]

    def total(col):
        return float(pd.to_numeric(r[col], errors="coerce").fillna(0).sum()) if col in r else float("nan")

    wall = total("cell_wall_s")
    parts = {col: total(col) for col, _ in OVERHEAD_PARTS}
    known = sum(v for v in parts.values() if np.isfinite(v))
    out = {"cells": int(len(r)), "run_wall_s": float((manifest or {}).get("elapsed_s") or float("nan")),
           "cell_wall_s": wall, **parts, "other_in_cell_s": wall - known if np.isfinite(wall) else float("nan"),
           "calib_wall_s": total("calib_wall_s"), "frame_write_s": total("frame_write_s")}
    out["timed_share"] = parts["render_timed_total_s"] / wall if wall and np.isfinite(wall) and wall > 0 else float("nan")
    by = []
    if "impl" in r and len(r):
        for impl, g in r.groupby("impl"):
            w = float(pd.to_numeric(g.get("cell_wall_s"), errors="coerce").fillna(0).sum())
            t = float(pd.to_numeric(g.get("render_timed_total_s", pd.Series(dtype=float)), errors="coerce").fillna(0).sum())
            by.append({"impl": str(impl), "cells": int(len(g)), "cell_wall_s": w, "timed_s": t,
                       "setup_s": float(pd.to_numeric(g.get("setup_s", pd.Series(dtype=float)), errors="coerce").fillna(0).sum()),
                       "metrics_s": float(pd.to_numeric(g.get("metrics_s", pd.Series(dtype=float)), errors="coerce").fillna(0).sum()),
                       "timed_share": t / w if w > 0 else float("nan")})
    out["by_impl"] = by
    return out


def format_overhead(o: dict) -> str:
    """The breakdown as text: ``rastray report RUN --overhead``."""
    def s(v):
        return "-" if v is None or not np.isfinite(v) else f"{v:7.1f} s"

    lines = [f"run wall time               {s(o['run_wall_s'])}   ({o['cells']} cells measured)",
             f"cells' own wall time        {s(o['cell_wall_s'])}"]
    for col, label in OVERHEAD_PARTS:
        lines.append(f"  {label:<52} {s(o[col])}")
    lines.append(f"  {'the rest (scene build, frame transfer, loop calibration)':<52} {s(o['other_in_cell_s'])}")
    lines.append(f"outside the cells: calibration {s(o['calib_wall_s'])}, frame files {s(o['frame_write_s'])}")
    share = o["timed_share"]
    lines.append(f"timed rendering / cells' wall time: {'-' if not np.isfinite(share) else f'{share:.0%}'}")
    if o["by_impl"]:
        lines.append(f"{'renderer':<20} {'cells':>5} {'cell wall':>10} {'timed':>9} {'setup':>9} {'metrics':>9} {'timed %':>8}")
        for b in o["by_impl"]:
            pct = "-" if not np.isfinite(b["timed_share"]) else f"{b['timed_share']:.0%}"
            lines.append(f"{b['impl']:<20} {b['cells']:>5} {b['cell_wall_s']:>9.1f}s {b['timed_s']:>8.1f}s "
                         f"{b['setup_s']:>8.1f}s {b['metrics_s']:>8.1f}s {pct:>8}")
    return "\n".join(lines)
