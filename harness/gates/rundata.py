"""The gate's view of a run directory: rows, frames, references, region masks, completeness.

Read errors of stored data (a truncated frame, a garbage reference) are :class:`CorruptInput`:
the gate reports them as unusable input (exit 3), never as a rendering failure.
"""
from __future__ import annotations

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
    """The gate's view of a run: ``rastray.harness.store.RunDir`` (the one owner of the run
    directory) plus what the gate needs on top (a row's frame AOVs, completeness, the
    manifest's failed references). Read errors become :class:`CorruptInput` (exit 3)."""

    def __init__(self, run_dir):
        from rastray.harness.store import RunDir, RunDirError

        self.path = Path(run_dir)
        if not self.path.is_dir():
            raise GateError(f"run directory not found: {self.path}")
        self.rd = RunDir(self.path)
        try:
            self.df = self.rd.table()
        except RunDirError as exc:
            raise GateError(str(exc)) from None
        need = {"cell_id", "scene", "impl", "status"}
        if not need <= set(self.df.columns):
            raise GateError(f"{self.path / 'results.parquet'}: missing column(s) "
                            f"{sorted(need - set(self.df.columns))}")
        try:
            self.manifest = self.rd.read_manifest()
        except Exception:
            self.manifest = {}
        self._frames: dict = {}
        self._derived: dict = {}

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

    def _guard(self, what: str, fn):
        from rastray.harness.store import RunDirError
        from rastray.impls.base import ReferenceCorrupt

        try:
            return fn()
        except (RunDirError, ReferenceCorrupt) as exc:
            raise CorruptInput(str(exc)) from None
        except READ_ERRORS as exc:
            raise CorruptInput(f"{what}: unreadable ({type(exc).__name__}: {exc})") from None

    def frame(self, row) -> dict:
        """The cell's AOVs as a dict (rgb, depth, normal, prim_id: the ones it has)."""
        rel = row.get("frame_path")
        if not rel:
            raise FileNotFoundError("no frame_path in the results row")
        if rel not in self._frames:
            f = self._guard(str(self.path / rel), lambda: self.rd.frame(row))
            self._frames[rel] = {k: getattr(f, k) for k in ("rgb", "depth", "normal", "prim_id")
                                 if getattr(f, k) is not None}
        return self._frames[rel]

    def maps(self, row) -> dict:
        """The cell's per-pixel metric maps stored with its frame (``flip``, ``ssim``; {} when the
        run stored none): a region's FLIP or SSIM is their mean over its mask."""
        rel = row.get("frame_path")
        if not rel:
            return {}
        return self._guard(str(self.path / rel), lambda: self.rd.frame_maps(row))

    def pixel_errors(self, row, ref_rel: str):
        """(per-pixel absolute error, max-channel |ref|) of the cell's rgb against a reference,
        computed once per cell however many pixel rules read it."""
        key = ("pixel_errors", row.get("frame_path"), ref_rel)
        if key not in self._derived:
            from rastray.harness import metrics

            ref = self.ref(ref_rel).frame.rgb
            rgb = self.frame(row).get("rgb")
            err, _ = metrics.pixel_errors(ref, rgb)
            mag = np.abs(np.asarray(ref, dtype=np.float64)).max(axis=-1)
            if len(self._derived) > 64:
                self._derived.clear()
            self._derived[key] = (err, mag)
        return self._derived[key]

    def ref(self, rel):
        """A reference, read and verified through the provider's codec."""
        return self._guard(str(self.path / rel), lambda: self.rd.reference(rel))

    def visibility_ref(self, row):
        return self._guard(f"visibility reference of {row.get('scene')}", lambda: self.rd.visibility_ref(row))

    def scene(self, row):
        return self.rd.scene(row)

    def masks(self, row, shape) -> dict:
        """The scene's region masks as the run stored them (computed once per scene)."""
        return self._guard(f"region masks of {row.get('scene')}", lambda: self.rd.masks(row, shape))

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
