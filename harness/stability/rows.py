"""One record per measurement: the row schema of ``stability.parquet`` and breaking points.

A series is (sweep, impl, settings_label, variant). ``broken`` is ``error_value > threshold``
unless a sweep says otherwise (NaN counts as broken); ``breaking_point`` is the first
``param_value`` of a series, in the order the suite lists the values, that is broken."""
from __future__ import annotations

import numpy as np

COLUMNS = ["sweep", "impl", "settings_label", "variant", "param", "param_value", "error_metric",
           "error_value", "threshold", "broken", "breaking_point", "status", "message"]
SERIES = ["sweep", "impl", "settings_label", "variant"]


def row(sweep, impl, label, param, value, metric, err, thr, *, variant="", status="ok",
        message="", broken=None, **extra) -> dict:
    """One measurement; ``broken`` defaults to ``not (err <= thr)`` for an ok row."""
    err = float(err) if err is not None else float("nan")
    if broken is None:
        broken = bool(not (err <= thr)) if status == "ok" else False
    return dict(sweep=sweep, impl=impl, settings_label=label, variant=variant, param=param,
                param_value=float(value), error_metric=metric, error_value=err,
                threshold=float(thr), broken=bool(broken), status=status, message=message, **extra)


def failed_rows(sweep, impl, label, param, values, metric, thr, status, message,
                variant="") -> list[dict]:
    """Rows for values that could not be measured ('unavailable' | 'unsupported' | 'error')."""
    return [row(sweep, impl, label, param, v, metric, np.nan, thr, variant=variant,
                status=status, message=message) for v in values]


def breaking_points(df):
    """Fill ``breaking_point``: per series (SERIES), the first broken param_value in row order."""
    import pandas as pd

    df = df.copy()
    bp = pd.Series(np.nan, index=df.index)
    for _, g in df.groupby(SERIES, sort=False, dropna=False):
        br = g[g["broken"].astype(bool)]
        if len(br):
            bp.loc[g.index] = br["param_value"].iloc[0]
    df["breaking_point"] = bp.astype(float)
    return df
