"""The run directory (docs/run-directory.md): append-only, provenance-stamped, atomic.

``cells/CELL.json`` is the source of truth, one record per cell, written with temp file + rename.
A record with status ``running`` is stored *before* a cell starts, so a crash of the whole run
leaves evidence and ``--resume`` reruns exactly the unfinished cells. ``results.parquet`` and
``results.csv`` are rebuilt from the records after every cell.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import time
from pathlib import Path

FINAL = ("ok", "unsupported", "unavailable", "error", "timeout")


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(v):
    if isinstance(v, float) and (math.isnan(v) or math.isinf(v)):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if hasattr(v, "item"):
        return _jsonable(v.item())
    return v


def git_revision(cwd: Path | None = None) -> dict:
    cwd = cwd or Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=10).stdout.strip() != ""
        return {"revision": rev or None, "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}


class RunDir:
    def __init__(self, path):
        self.path = Path(path)
        self.cells_dir = self.path / "cells"
        self.frames = self.path / "frames"
        self.refs = self.path / "refs"

    def create(self) -> "RunDir":
        for d in (self.path, self.cells_dir, self.frames, self.refs):
            d.mkdir(parents=True, exist_ok=True)
        return self

    # ---------------------------------------------------------------- manifest
    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def read_manifest(self) -> dict:
        try:
            return json.loads(self.manifest_path.read_text())
        except FileNotFoundError:
            return {}

    def write_manifest(self, manifest: dict) -> None:
        atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2, sort_keys=True, default=str))

    def update_manifest(self, **changes) -> dict:
        m = self.read_manifest()
        m.update(changes)
        self.write_manifest(m)
        return m

    # ---------------------------------------------------------------- cell records
    def record_path(self, cell_id: str) -> Path:
        return self.cells_dir / f"{cell_id}.json"

    def write_record(self, row: dict) -> None:
        row = {k: _jsonable(v) for k, v in row.items()}
        atomic_write_text(self.record_path(row["cell_id"]), json.dumps(row, sort_keys=True))

    def read_records(self) -> list[dict]:
        rows = []
        for p in sorted(self.cells_dir.glob("*.json")):
            try:
                rows.append(json.loads(p.read_text()))
            except ValueError:
                continue  # a torn file cannot exist (atomic writes), but never fail the run on it
        return rows

    def finished_ids(self) -> set[str]:
        return {r["cell_id"] for r in self.read_records() if r.get("status") in FINAL}

    # ---------------------------------------------------------------- results table
    def write_results(self) -> "object":
        import pandas as pd

        rows = self.read_records()
        df = pd.DataFrame(rows)
        if not df.empty:
            for col in df.columns:
                if df[col].dtype == object or pd.api.types.is_string_dtype(df[col].dtype):
                    vals = df[col].dropna()
                    if len(vals) and all(v in ("inf", "-inf") or isinstance(v, (int, float)) for v in vals):
                        df[col] = pd.to_numeric(df[col].replace({"inf": math.inf, "-inf": -math.inf}))
            front = [c for c in ("cell_id", "scene", "impl", "settings_label", "status", "render_s",
                                 "psnr") if c in df.columns]
            df = df[front + [c for c in df.columns if c not in front]]
            df = df.sort_values(["scene", "impl", "settings_label"], kind="stable").reset_index(drop=True)
            # mixed-type settings columns (a field that is str in one renderer, int in another)
            for col in df.columns:
                if df[col].dtype == object:
                    kinds = {type(v) for v in df[col].dropna()}
                    if len(kinds) > 1:
                        df[col] = df[col].map(lambda v: v if v is None else str(v))
        tmp = self.path / f".results.{os.getpid()}.tmp.parquet"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.path / "results.parquet")
        tmp = self.path / f".results.{os.getpid()}.tmp.csv"
        df.to_csv(tmp, index=False)
        os.replace(tmp, self.path / "results.csv")
        return df

    def results(self):
        import pandas as pd

        return pd.read_parquet(self.path / "results.parquet")


def now_utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
