"""The gate's view of a run directory: rows, frames, references, region masks, completeness.

Read errors of stored data (a truncated frame, a garbage reference) are :class:`CorruptInput`:
the gate reports them as unusable input (exit 3), never as a rendering failure.
"""
from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from .rules import GateError

# what reading a damaged .npz raises (numpy/zipfile/pickle guards)
READ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def _roles(impl: str) -> tuple[str, str]:
    """A renderer's declared family and origin from the registry ('' when it is not installed)."""
    try:
        from rastray.impls import base

        cls = base.get(impl)
    except Exception:
        return "", ""
    return getattr(cls, "family", ""), getattr(cls, "origin", "ours")


class CorruptInput(Exception):
    """A stored frame or reference of the run cannot be read (names the file)."""

def _is_missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


_FLOAT_WORDS = {"inf": math.inf, "-inf": -math.inf, "Infinity": math.inf, "-Infinity": -math.inf}


def _cell_value(v):
    """A results value as the gate reads it: NaN -> None, 'inf' strings (JSON records) -> float."""
    if isinstance(v, str) and v in _FLOAT_WORDS:
        return _FLOAT_WORDS[v]
    if isinstance(v, np.generic):
        v = v.item()
    return None if _is_missing(v) else v


class _RunData:
    """A run directory's results, frames and references, loaded lazily and cached."""

    def __init__(self, run_dir):
        import pandas as pd

        self.path = Path(run_dir)
        p = self.path / "results.parquet"
        if not self.path.is_dir():
            raise GateError(f"run directory not found: {self.path}")
        try:
            self.df = pd.read_parquet(p)
        except FileNotFoundError as exc:
            raise GateError(f"{self.path}: no results.parquet (not a finished run?)") from exc
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise GateError(f"{p}: unreadable: {exc}") from exc
        need = {"cell_id", "scene", "impl", "status"}
        if not need <= set(self.df.columns):
            raise GateError(f"{p}: missing column(s) {sorted(need - set(self.df.columns))}")
        try:
            self.manifest = json.loads((self.path / "manifest.json").read_text())
        except (FileNotFoundError, ValueError):
            self.manifest = {}
        self._frames: dict = {}
        self._refs: dict = {}
        self._masks: dict = {}
        self._scenes: dict = {}

    def rows(self) -> list[dict]:
        rows = []
        for r in self.df.to_dict(orient="records"):
            r = {k: _cell_value(v) for k, v in r.items()}
            r.setdefault("suite", self.manifest.get("suite", ""))
            if r.get("suite") is None:
                r["suite"] = self.manifest.get("suite", "")
            r["settings_label"] = r.get("settings_label") or "default"
            if not r.get("impl_family"):  # runs written before rows carried the renderer's roles
                r["impl_family"], r["impl_origin"] = _roles(str(r.get("impl", "")))
            rows.append(r)
        return rows

    def frame(self, row):
        rel = row.get("frame_path")
        if not rel:
            raise FileNotFoundError("no frame_path in the results row")
        if rel not in self._frames:
            try:
                with np.load(self.path / rel, allow_pickle=False) as z:
                    self._frames[rel] = {k: z[k] for k in z.files}
            except READ_ERRORS as exc:
                raise CorruptInput(f"{self.path / rel}: unreadable frame ({type(exc).__name__}: {exc})") from exc
        return self._frames[rel]

    def ref(self, rel):
        if rel not in self._refs:
            from types import SimpleNamespace

            try:
                with np.load(self.path / rel, allow_pickle=False) as z:
                    arr = {k[6:] if k.startswith("frame_") else k: z[k] for k in z.files if k != "header"}
            except READ_ERRORS as exc:
                raise CorruptInput(f"{self.path / rel}: unreadable reference ({type(exc).__name__}: {exc})") from exc
            self._refs[rel] = SimpleNamespace(frame=SimpleNamespace(
                rgb=arr.get("rgb"), depth=arr.get("depth"), normal=arr.get("normal"),
                prim_id=arr.get("prim_id")), variance=arr.get("variance"))
        return self._refs[rel]

    def visibility_ref(self, row):
        key = row.get("scene_key")
        cands = sorted((self.path / "refs").glob(f"{key}-visibility-*.npz")) if key else []
        return self.ref(str(cands[0].relative_to(self.path))) if cands else None

    def scene(self, row):
        """Rebuild the cell's scene from its generator and parameters (None if impossible)."""
        key = row.get("scene_key")
        if key in self._scenes:
            return self._scenes[key]
        sc = None
        gen = row.get("generator") or ""
        try:
            params = json.loads(row.get("scene_params") or "{}")
            if gen and not gen.startswith("file:"):
                from rastray.scenes import generators
                sc = generators.make(gen, **params)
            elif gen.startswith("file:"):
                from rastray.scenes import io as scene_io
                sc = scene_io.load(gen[5:])
            if sc is not None and "width" in row and row.get("width") and (
                    sc.camera.width, sc.camera.height) != (row["width"], row["height"]):
                sc = sc.with_resolution(int(row["width"]), int(row["height"]))
            if sc is not None and key and sc.key != key:
                sc = None  # the generator changed since the run: its regions would be wrong
        except Exception:
            sc = None
        self._scenes[key] = sc
        return sc

    def masks(self, row, shape) -> dict:
        key = row.get("scene_key")
        if key not in self._masks:
            from rastray.harness.regions import region_masks

            vis = self.visibility_ref(row)
            src = vis if vis is not None else (self.ref(row["ref_path"]) if row.get("ref_path") else None)
            m = region_masks(src.frame, self.scene(row))[0] if src is not None else {}
            self._masks[key] = {k: v for k, v in m.items() if v.shape == tuple(shape)}
        return self._masks[key]



    # ---------------------------------------------------------------- completeness
    def completeness(self) -> str:
        """'' for a finished run with a row per planned cell, else why it is incomplete."""
        planned = self.manifest.get("cells_planned")
        n = len(self.df)
        why = []
        if not self.manifest:
            why.append("no manifest.json")
        elif not self.manifest.get("finished"):
            why.append("the run has no 'finished' stamp (killed, or still running)")
        if planned is not None and n < int(planned):
            why.append(f"{n} of {planned} planned cells have rows")
        running = int((self.df["status"] == "running").sum()) if "status" in self.df else 0
        if running:
            why.append(f"{running} cell(s) still 'running'")
        return "; ".join(why)

    def reference_errors(self, row) -> list[str]:
        """Messages of the run's failed references for this cell's scene (manifest)."""
        out = []
        for e in self.manifest.get("reference_errors", []) or []:
            if not isinstance(e, dict):
                continue
            ref = str(e.get("ref", ""))
            key = row.get("scene_key") or ""
            if (key and ref.startswith(str(key))) or (e.get("scene") and e.get("scene") == row.get("scene")):
                out.append(f"{ref}: {e.get('status', 'error')}: {e.get('message', '')}".strip())
        return out

    def frame_aovs(self, row) -> set:
        """The AOVs stored in the cell's frame (empty when it has none)."""
        if not row.get("frame_path"):
            return set()
        return {k for k, v in self.frame(row).items() if getattr(v, "size", 0)}
