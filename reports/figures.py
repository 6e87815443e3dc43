"""Interactive figures (plotly) drawn from what ``rastray.reports.analysis`` computes.

Every figure is returned as a ``plotly.graph_objects.Figure``; ``to_div`` turns it into an HTML
fragment without the library (the page inlines plotly.js once). Text from the run (scene names,
settings labels) is HTML-escaped before it reaches plotly, whose labels accept markup.
"""
from __future__ import annotations

import html

import numpy as np
import pandas as pd

from . import analysis

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]
LAYOUT = dict(template="plotly_white", height=380, margin=dict(l=60, r=20, t=50, b=50),
              legend=dict(orientation="h", y=-0.2), font=dict(size=12))


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def colour_of(impls) -> dict:
    return {impl: PALETTE[i % len(PALETTE)] for i, impl in enumerate(sorted(set(impls)))}


def to_div(fig, div_id: str) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                       config={"displaylogo": False, "responsive": True})


def plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def trade_figure(df: pd.DataFrame, *, title: str, quality: str = "psnr", target: float | None = None,
                 colours: dict | None = None):
    """Error against warm time for every settings point of every renderer of one scene; the
    Pareto front (over all renderers) as a line, the cheapest point reaching ``target`` starred."""
    import plotly.graph_objects as go

    colours = colours or colour_of(df["impl"])
    d = df.copy()
    d["_t"] = pd.to_numeric(d["render_s"], errors="coerce")
    d["_q"] = pd.to_numeric(d[quality], errors="coerce")
    # an identical image has PSNR +inf: draw it on a ceiling above every finite point
    finite = d["_q"][np.isfinite(d["_q"])]
    ceiling = max(160.0, float(finite.max()) + 10.0) if len(finite) else 160.0
    exact = d["_q"] == np.inf
    d.loc[exact, "_q"] = ceiling
    d["_lbl"] = [esc(s) + (" (identical: ∞ dB, drawn at the top)" if e else "")
                 for s, e in zip(d["settings_label"], exact)]
    d = d[np.isfinite(d["_t"]) & np.isfinite(d["_q"])]
    fig = go.Figure()
    for impl, g in d.groupby("impl"):
        fig.add_trace(go.Scatter(
            x=g["_t"] * 1e3, y=g["_q"], mode="markers", name=esc(impl),
            marker=dict(size=9, color=colours.get(impl)),
            text=list(g["_lbl"]),
            hovertemplate="%{text}<br>%{x:.3g} ms<br>" + quality + " %{y:.3g}<extra>" + esc(impl) + "</extra>"))
    if len(d):
        front = analysis.pareto_front(d["_t"].to_numpy(), -d["_q"].to_numpy())
        f = d[front].sort_values("_t")
        fig.add_trace(go.Scatter(x=f["_t"] * 1e3, y=f["_q"], mode="lines", name="Pareto front",
                                 line=dict(color="#444", dash="dot", shape="hv"), hoverinfo="skip"))
    if target is not None and len(d):
        best = analysis.cheapest_reaching(d, quality=quality, target=target)
        if len(best):
            fig.add_trace(go.Scatter(
                x=best["_t"] * 1e3, y=best["_q"], mode="markers", name=f"cheapest reaching {target:g}",
                marker=dict(symbol="star", size=16, color="rgba(0,0,0,0)",
                            line=dict(color="#000", width=1.5)),
                text=[esc(f"{i}: {s}") for i, s in zip(best["impl"], best["settings_label"])],
                hovertemplate="%{text}<extra></extra>"))
        fig.add_hline(y=target, line=dict(color="#999", dash="dash", width=1))
    fig.update_layout(**LAYOUT, title=esc(title))
    fig.update_xaxes(type="log", title="warm frame time (ms)")
    fig.update_yaxes(title=f"{quality.upper()} vs reference" + (" (dB)" if quality == "psnr" else ""))
    return fig


def growth_figure(df: pd.DataFrame, *, axis: str, title: str, colours: dict | None = None):
    """Time against ``axis`` on log-log axes: warm frame time (filled) with its power-law fit and
    slope, setup time (open markers) apart, and the crossover of the frame-time fits if any.
    Returns (figure, fits {impl: Fit}, crossovers [(impl_a, impl_b, x)])."""
    import plotly.graph_objects as go

    colours = colours or colour_of(df["impl"])
    fig = go.Figure()
    fits = {}
    for impl, g in df.groupby("impl"):
        x = pd.to_numeric(g[axis], errors="coerce").to_numpy(dtype=float)
        y = pd.to_numeric(g["render_s"], errors="coerce").to_numpy(dtype=float)
        c = colours.get(impl)
        fit = analysis.fit_loglog(x, y)
        fits[impl] = fit
        label = esc(impl) + (f" frame (slope {fit.slope:.2f})" if fit else " frame")
        fig.add_trace(go.Scatter(x=x, y=y * 1e3, mode="markers", name=label,
                                 marker=dict(size=9, color=c),
                                 text=[esc(s) for s in g["scene"]],
                                 hovertemplate="%{text}<br>%{x:.3g}<br>%{y:.3g} ms<extra></extra>"))
        if fit:
            xs = np.geomspace(fit.xmin, fit.xmax, 20)
            fig.add_trace(go.Scatter(x=xs, y=fit(xs) * 1e3, mode="lines", showlegend=False,
                                     line=dict(color=c), hoverinfo="skip"))
        if "setup_s" in g:
            s = pd.to_numeric(g["setup_s"], errors="coerce").to_numpy(dtype=float)
            comp = pd.to_numeric(g.get("compile_s", pd.Series(np.nan, index=g.index)), errors="coerce")
            build = pd.to_numeric(g.get("build_s", pd.Series(np.nan, index=g.index)), errors="coerce")
            sfit = analysis.fit_loglog(x, s)
            fig.add_trace(go.Scatter(
                x=x, y=s * 1e3, mode="markers", name=esc(impl) + (f" setup (slope {sfit.slope:.2f})" if sfit else " setup"),
                marker=dict(size=9, color=c, symbol="circle-open"),
                customdata=np.stack([comp.to_numpy(dtype=float) * 1e3, build.to_numpy(dtype=float) * 1e3], axis=1),
                hovertemplate="setup %{y:.3g} ms<br>compile %{customdata[0]:.3g} ms<br>"
                              "build %{customdata[1]:.3g} ms<extra></extra>"))
    cross = []
    impls = sorted(k for k, v in fits.items() if v)
    for i, a in enumerate(impls):
        for b in impls[i + 1:]:
            x = analysis.crossover(fits[a], fits[b])
            if x is not None:
                cross.append((a, b, x))
                fig.add_vline(x=x, line=dict(color="#666", dash="dash", width=1))
                fig.add_annotation(x=np.log10(x), y=1, yref="paper", showarrow=False,
                                   text=esc(f"crossover {a} / {b} at {x:.3g}"), yanchor="bottom")
    fig.update_layout(**LAYOUT, title=esc(title))
    fig.update_xaxes(type="log", title="triangles" if axis == "num_triangles" else "pixels")
    fig.update_yaxes(type="log", title="time (ms)")
    return fig, fits, cross


SERIES = ("impl", "settings_label", "variant")


def stability_figure(df: pd.DataFrame, *, title: str, colours: dict | None = None):
    """Error against the swept parameter, one line per series (renderer, settings, variant), its
    breaking point marked (a dashed line at a numeric ``breaking_point``, or the first row
    flagged True). Returns (figure, [(series label, breaking point)])."""
    import plotly.graph_objects as go

    if "status" in df:
        df = df[df["status"].astype(str).isin(["ok", "nan", "None"]) | df["status"].isna()]
    keys = [k for k in SERIES if k in df]
    impls = df["impl"] if "impl" in df else pd.Series(["all"] * len(df))
    colours = colours or colour_of(impls)
    fig = go.Figure()
    breaks = []
    dashes = ["solid", "dot", "dash", "longdash", "dashdot", "longdashdot"]
    groups = df.groupby(keys, sort=True, dropna=False) if keys else [((), df)]
    seen: dict = {}
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        parts = [str(k) for k in key if str(k) not in ("", "nan", "None", "default")]
        label = " ".join(parts) or "all"
        impl = str(key[0]) if keys and keys[0] == "impl" else "all"
        n = seen.get(impl, 0)
        seen[impl] = n + 1
        g = g.sort_values("param_value")
        x = pd.to_numeric(g["param_value"], errors="coerce")
        y = pd.to_numeric(g["error_value"], errors="coerce")
        c = colours.get(impl, PALETTE[0])
        fig.add_trace(go.Scatter(x=x, y=y, mode="lines+markers", name=esc(label),
                                 line=dict(color=c, dash=dashes[n % len(dashes)])))
        bp = breaking_point(g)
        if bp is not None:
            breaks.append((label, bp))
            yb = y[x == bp]
            fig.add_trace(go.Scatter(x=[bp], y=[float(yb.iloc[0]) if len(yb) and np.isfinite(yb.iloc[0]) else float(np.nanmax(y))],
                                     mode="markers", marker=dict(symbol="x", size=13, color=c),
                                     showlegend=False, name=esc(f"{label} breaks at {bp:g}")))
            fig.add_vline(x=bp, line=dict(color=c, dash="dash", width=1))
    metric = str(df["error_metric"].iloc[0]) if "error_metric" in df and len(df) else "error"
    param = str(df["param"].iloc[0]) if "param" in df and len(df) else "parameter"
    if "threshold" in df:
        th = pd.to_numeric(df["threshold"], errors="coerce").dropna().unique()
        if len(th) == 1 and th[0] > 0:  # where "broken" begins (error above it)
            fig.add_hline(y=float(th[0]), line=dict(color="#999", dash="dot", width=1),
                          annotation_text=esc(f"threshold {th[0]:g}"), annotation_position="top left")
    fig.update_layout(**{**LAYOUT, "height": 380 + 18 * max(0, len(fig.data) // 2 - 4)}, title=esc(title))
    xs = pd.to_numeric(df["param_value"], errors="coerce").dropna()
    log_x = bool(len(xs) and (xs > 0).all() and xs.max() / max(xs.min(), 1e-300) > 100)
    fig.update_xaxes(type="log" if log_x else "linear", title=esc(param))
    ys = pd.to_numeric(df["error_value"], errors="coerce").dropna()
    log_y = bool(len(ys) and (ys > 0).all() and ys.max() / max(ys.min(), 1e-300) > 100)
    fig.update_yaxes(type="log" if log_y else "linear", title=esc(metric))
    return fig, breaks


def breaking_point(g: pd.DataFrame) -> float | None:
    """The breaking point of one renderer's sweep: a numeric ``breaking_point`` column (same on
    every row), or the first ``param_value`` of a row flagged True; None if it never breaks."""
    if "breaking_point" not in g or g.empty:
        return None
    col = g["breaking_point"]
    vals = col.dropna()
    if vals.empty:
        return None
    if col.dtype == bool or all(isinstance(v, (bool, np.bool_)) for v in vals):
        flagged = g[col.map(lambda v: v is True or v is np.True_)]
        if flagged.empty:
            return None
        return float(pd.to_numeric(flagged["param_value"], errors="coerce").iloc[0])
    v = pd.to_numeric(col, errors="coerce").dropna()
    return float(v.iloc[0]) if len(v) else None
