"""The runner: resolve who is measured, run the named sweeps, fill breaking points, write
``stability.parquet`` and ``.csv`` atomically, summarise one line per series."""
from __future__ import annotations

import math
import os
import time
import traceback
from pathlib import Path

import numpy as np

from rastray.scenes import stability as st

from .rows import COLUMNS, SERIES, breaking_points, row
from .subjects import discover
from .sweeps import SWEEPS


def run(size: str = "small", sweeps=None, impls=None, ctx=None, progress=None):
    """Run the named sweeps (all by default) at ``size`` over every renderer the registry offers
    (or only ``impls``); returns a pandas DataFrame (one row per measurement, COLUMNS first)."""
    import pandas as pd

    suite = st.load_suite(size)
    names = list(sweeps) if sweeps else list(SWEEPS)
    unknown = [n for n in names if n not in SWEEPS]
    if unknown:
        raise ValueError(f"unknown sweep(s) {unknown}; known: {sorted(SWEEPS)}")
    ctx = ctx or discover(impls)
    rows: list[dict] = []
    for n in names:
        spec = suite[n]
        t0 = time.perf_counter()
        c = ctx if spec.get("emulate", True) else ctx.without_emulation()  # emulation: slow
        try:
            got = SWEEPS[n](spec, c)
        except Exception as exc:
            got = [row(n, "-", "-", "-", np.nan, "-", np.nan, spec.get("threshold", 0),
                       status="error", message="".join(traceback.format_exception_only(
                           type(exc), exc)).strip()[:500])]
        for r in got:
            r["sweep_s"] = time.perf_counter() - t0
        rows += got
        if progress:
            progress(n, got, time.perf_counter() - t0)
    for impl, why in ctx.missing:
        rows.append(row("renderers", impl, "-", "-", np.nan, "-", np.nan, 0,
                        status="unavailable", message=why))
    df = pd.DataFrame(rows)
    for c in COLUMNS:
        if c not in df:
            df[c] = np.nan
    df = breaking_points(df)
    df["series"] = (df["impl"].astype(str) + " " + df["settings_label"].astype(str) + " "
                    + df["variant"].fillna("").astype(str)).str.strip()
    extra = [c for c in df.columns if c not in COLUMNS]
    return df[COLUMNS + extra]


def write(df, out_dir) -> tuple[Path, Path]:
    """Write ``stability.parquet`` and ``stability.csv`` atomically (temp file + rename)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pq, csv = out / "stability.parquet", out / "stability.csv"
    df = df.copy()
    for c in df.columns:     # mixed object columns (e.g. case names with NaN) as strings
        if df[c].dtype == object:
            df[c] = df[c].map(lambda x: x if isinstance(x, str) else ("" if x is None or
                                                                      (isinstance(x, float) and
                                                                       math.isnan(x)) else str(x)))
    for path, writer in ((pq, lambda p: df.to_parquet(p, index=False)),
                         (csv, lambda p: df.to_csv(p, index=False))):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        writer(tmp)
        os.replace(tmp, path)
    return pq, csv


def summary(df) -> list[str]:
    """One line per series: its breaking point (or 'holds')."""
    lines = []
    ok = df[df["status"] == "ok"]
    for key, g in ok.groupby(SERIES, sort=False, dropna=False):
        bp = g["breaking_point"].iloc[0]
        where = "holds" if not np.isfinite(bp) else f"breaks at {g['param'].iloc[0]}={bp:g}"
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]:<10} {where}")
    bad = df[df["status"] != "ok"]
    for key, g in bad.groupby(["sweep", "impl", "settings_label", "status"], sort=False):
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]}: {g['message'].iloc[0]}")
    return lines


