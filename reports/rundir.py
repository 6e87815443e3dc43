"""The report's view of a run directory: a thin layer over rastray.harness.store.RunDir, the run
directory's one owner (rows, frames, references through the provider's codec, region masks).

Tolerant on purpose: a report of a half-finished or older run is still worth reading, so a missing
optional file (gates, stability, frames) becomes an empty table, never an exception.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from rastray.harness.store import RunDir, RunDirError

#: statuses, worst last (a cell's gate status is the worst of its rules)
GATE_ORDER = ("pass", "warn", "fail", "error")


@dataclass
class Run:
    path: Path
    manifest: dict
    results: pd.DataFrame
    gates: pd.DataFrame = field(default_factory=pd.DataFrame)
    stability: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def rundir(self) -> RunDir:
        if "_rundir" not in self.__dict__:
            self.__dict__["_rundir"] = RunDir(self.path)
        return self.__dict__["_rundir"]

    def regions(self, scene_key) -> tuple[dict, dict]:
        """The scene's region masks as the run stored them ({} and a note when it stored none)."""
        try:
            return self.rundir.regions(str(scene_key))
        except (FileNotFoundError, RunDirError) as exc:
            return {}, {"all": str(exc)}

    def resolve(self, rel, *folders: str) -> Path | None:
        """A path from a results column, relative to the run directory (or one of ``folders``)."""
        if rel is None or (isinstance(rel, float) and np.isnan(rel)) or str(rel) == "":
            return None
        p = Path(str(rel))
        for cand in (p if p.is_absolute() else self.path / p,
                     *(self.path / f / p.name for f in folders)):
            if cand.is_file():
                return cand
        return None

    def host_key(self) -> str:
        """What timings depend on (DESIGN.md: reports never mix timings across hosts)."""
        h = self.manifest.get("host") or self.manifest.get("host_fingerprint") or {}
        if isinstance(h, dict):
            return f"{h.get('cpu', '?')}|{h.get('cores', '?')}|{h.get('hostname', '?')}"
        return str(h)


def _read_table(path: Path) -> pd.DataFrame:
    pq, csv = path.with_suffix(".parquet"), path.with_suffix(".csv")
    if pq.is_file():
        return pd.read_parquet(pq)
    if csv.is_file():
        return pd.read_csv(csv)
    return pd.DataFrame()


def _num(df: pd.DataFrame, col: str) -> None:
    if col in df.columns:
        df[col] = pd.to_numeric(df[col], errors="coerce")


def load_run(run_dir) -> Run:
    """Read ``manifest.json``, the results (RunDir.table: parquet, csv or cells/),
    ``gates.parquet`` and ``stability.parquet``. Raises ``FileNotFoundError`` when the directory
    holds no results (or they cannot be read: the report has nothing to show)."""
    run_dir = Path(run_dir).resolve()
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a directory")
    rd = RunDir(run_dir)
    try:
        manifest = rd.read_manifest()
    except RunDirError as exc:
        manifest = {"manifest_error": str(exc)}
    try:
        results = rd.table().copy()
    except RunDirError as exc:
        raise FileNotFoundError(str(exc)) from None
    for col, default in (("cell_id", None), ("scene", "?"), ("impl", "?"), ("status", "ok"),
                         ("settings_label", "default"), ("error", "")):
        if col not in results.columns:
            results[col] = default
    if results["cell_id"].isna().any():
        results["cell_id"] = [c if isinstance(c, str) else f"{s}--{i}--{n}" for n, (c, s, i) in
                              enumerate(zip(results["cell_id"], results["scene"], results["impl"]))]
    results["settings_label"] = results["settings_label"].fillna("default").astype(str)
    results["error"] = results["error"].fillna("").astype(str)
    if "pixels" not in results.columns and {"width", "height"} <= set(results.columns):
        results["pixels"] = pd.to_numeric(results["width"], errors="coerce") * \
            pd.to_numeric(results["height"], errors="coerce")
    # the numeric columns the report reads exist (NaN where the run has none), so a run where
    # nothing finished still reports
    for col in ("render_s", "render_iqr_s", "setup_s", "compile_s", "build_s", "psnr", "rmse",
                "ssim", "flip", "num_triangles", "num_spheres", "num_lights", "pixels", "width", "height"):
        if col not in results.columns:
            results[col] = np.nan
        _num(results, col)
    gates = _read_table(run_dir / "gates")
    stability = _read_table(run_dir / "stability")
    run = Run(run_dir, manifest, results.reset_index(drop=True), gates, stability)
    run.__dict__["_rundir"] = rd
    return run


def latest_gates(run: Run) -> pd.DataFrame:
    """The verdict rows of the most recent ``rastray gate`` (gates.parquet is append-only and
    stamps each gating with ``gated_at``)."""
    g = run.gates
    if g.empty or not {"cell_id", "status"} <= set(g.columns):
        return g.iloc[0:0] if not g.empty else g
    if "gated_at" in g.columns and g["gated_at"].notna().any():
        g = g[g["gated_at"] == g["gated_at"].dropna().max()]
    return g


def gate_status(run: Run) -> pd.Series:
    """Per cell: the worst verdict of the latest gating (pass < warn < fail < error; skipped
    rules ignored) for cells that finished, else the results' status. Indexed like
    ``run.results``."""
    status = run.results["status"].astype(str).copy()
    g = latest_gates(run)
    if g.empty:
        return status
    rank = {s: i for i, s in enumerate(GATE_ORDER)}
    worst = {}
    for cid, st in zip(g["cell_id"], g["status"].astype(str)):
        if st not in rank:
            continue
        if cid not in worst or rank[st] > rank[worst[cid]]:
            worst[cid] = st
    for i, (cid, st) in enumerate(zip(run.results["cell_id"], status)):
        if st == "ok" and cid in worst:
            status.iloc[i] = worst[cid]
    return status


def gate_details(run: Run) -> dict[str, list[str]]:
    """Per cell id: one line per rule that warned, failed or errored in the latest gating."""
    g = latest_gates(run)
    out: dict[str, list[str]] = {}
    if g.empty:
        return out
    for r in g.to_dict("records"):
        if str(r.get("status")) not in ("warn", "fail", "error"):
            continue
        m, reg = str(r.get("metric") or ""), str(r.get("region") or "all")
        # metrics computed per region already carry their region ("psnr@~mirror")
        where = (m if m.endswith(f"@{reg}") else f"{m}@{reg}") if m else ""
        val, lim = r.get("value"), r.get("limit")
        nums = ""
        try:
            nums = f" {float(val):.4g} vs limit {float(lim):.4g}"
        except (TypeError, ValueError):
            pass
        msg = str(r.get("message") or "").strip()
        out.setdefault(r["cell_id"], []).append(
            f"{r.get('status')}: {r.get('rule', '')} {where}{nums}".strip() + (f" ({msg})" if msg else ""))
    return out


def load_arrays(path: Path | None) -> dict[str, np.ndarray]:
    """Arrays of a frame (frames/CELL.npz) or a reference (refs/*.npz, read and verified through
    the reference provider's codec: a corrupt reference shows as absent); {} when absent or
    unreadable."""
    if path is None:
        return {}
    path = Path(path)
    if path.parent.name == "refs":
        try:
            ref = RunDir(path.parent.parent).reference(str(path.relative_to(path.parent.parent)))
        except Exception:
            return {}
        out = dict(ref.frame.arrays())
        for k in ("uv", "variance"):
            if getattr(ref, k, None) is not None:
                out[k] = getattr(ref, k)
        return out
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except Exception:
        return {}
    return {k: v for k, v in out.items() if isinstance(v, np.ndarray) and v.dtype != object}


def visibility_ref_path(run: Run, scene_key) -> Path | None:
    """The visibility reference of a scene (refs/KEY-visibility-Nspp.npz), if the run kept one."""
    hits = sorted((run.path / "refs").glob(f"{scene_key}-visibility-*.npz"))
    return hits[0] if hits else None
