"""The run directory (docs/run-directory.md): its one owner, for writing and for reading.

``cells/CELL.json`` is the source of truth, one record per cell, written with temp file + rename.
A record with status ``running`` is stored *before* a cell starts, so a crash of the whole run
leaves evidence and ``--resume`` reruns exactly the unfinished cells. ``results.parquet`` and
``results.csv`` are rebuilt from the records after every cell.

Readers (the gate, the report, tests) use the same :class:`RunDir`: ``rows()``, ``scene(row)``
(rebuilt from the row's scene spec), ``frame(row)``, ``reference(ref_id)`` (through the reference
provider's codec, verified), ``visibility_ref(row)`` and ``regions(scene_key)`` (the region masks,
computed once per scene during the run and stored as ``refs/SCENEKEY.regions.npz``). None of it
loads Warp or the reference's renderer (tests check it): a finished run is judged from its files.

Only the run (``rastray.harness.run``, the client of the executors) writes, and only while it
holds the run directory's lock (:meth:`RunDir.lock`).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

FINAL = ("ok", "unsupported", "unavailable", "error", "timeout")
LOCK_NAME = ".lock"
LOCK_OWNER = ".lock.json"
REGIONS_SUFFIX = ".regions.npz"


class RunDirError(Exception):
    """A run directory that cannot be read: one line naming the file and what is wrong."""


class RunDirLocked(RunDirError):
    """Another live process holds the run directory's lock."""


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def copy_file(src: Path, dst: Path) -> None:
    """A real copy (never a hard link: a link would let a write to one corrupt the other),
    atomically (``.NAME.PID.tmp`` + rename)."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    try:
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)


def _jsonable(v):
    if isinstance(v, float) and (math.isnan(v) or math.isinf(v)):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if hasattr(v, "item"):
        return _jsonable(v.item())
    return v


_FLOAT_WORDS = {"inf": math.inf, "-inf": -math.inf, "Infinity": math.inf, "-Infinity": -math.inf}


def cell_value(v):
    """A stored value as readers use it: NaN -> None, 'inf' strings (JSON records) -> float."""
    if isinstance(v, str) and v in _FLOAT_WORDS:
        return _FLOAT_WORDS[v]
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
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


def now_utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


# ------------------------------------------------------------------------------ scenes
def build_scene(spec: dict):
    """The scene of a spec: ``{"generator": NAME, "params": {...}}`` or ``{"file": PATH,
    "params": {width, height}}`` (a suite's resolution override of a scene file)."""
    if spec.get("pickle"):  # a built scene shipped with a job to a remote worker (executors.dask)
        import pickle

        with open(spec["pickle"], "rb") as fh:
            return pickle.load(fh)
    if spec.get("file"):
        from rastray.scenes.io import load_scene

        sc = load_scene(spec["file"])
        over = spec.get("params") or {}
        if over.get("width") or over.get("height"):
            cam = sc.camera
            sc = sc.replace(camera=cam.replace(width=int(over.get("width", cam.width)),
                                               height=int(over.get("height", cam.height))))
        return sc
    from rastray.scenes.generators import make

    return make(spec["generator"], **(spec.get("params") or {}))


def spec_from_row(row: dict) -> dict:
    """A row's scene spec (the ``scene_spec`` column; older rows: generator + scene_params)."""
    raw = row.get("scene_spec")
    if isinstance(raw, str) and raw.strip():
        return json.loads(raw)
    gen = str(row.get("generator") or "")
    params = row.get("scene_params")
    if isinstance(params, str):
        params = json.loads(params) if params.strip() else {}
    params = dict(params) if isinstance(params, dict) else {}
    if gen.startswith("file:"):
        return {"file": gen[5:], "params": params}
    if not gen:
        raise ValueError("the row names no generator or scene file")
    return {"generator": gen, "params": params}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stray_temp(folder: Path, *, only_dead: bool = False) -> list[Path]:
    """Remove ``.NAME.PID.tmp*`` files (atomic writes a killed process left). With ``only_dead``
    (a folder other processes write too, e.g. the reference cache) only those whose PID is gone."""
    import re

    removed = []
    pat = re.compile(r"^\..+\.(\d+)\.tmp(\..*)?$")
    if not Path(folder).is_dir():
        return removed
    for p in Path(folder).glob(".*"):
        m = pat.match(p.name)
        if not m or not p.is_file():
            continue
        if only_dead and _pid_alive(int(m.group(1))):
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


class RunDir:
    """One run directory: ``manifest.json``, ``cells/``, ``results.*``, ``frames/``, ``refs/``."""

    def __init__(self, path):
        self.path = Path(path)
        self.cells_dir = self.path / "cells"
        self.frames = self.path / "frames"
        self.refs = self.path / "refs"
        self._lock = None
        self._frames: dict = {}
        self._refs: dict = {}
        self._regions: dict = {}
        self._computed_masks: dict = {}  # masks of a run that stored none, computed once here
        self._scenes: dict = {}
        self._df = None

    def create(self) -> "RunDir":
        for d in (self.path, self.cells_dir, self.frames, self.refs):
            d.mkdir(parents=True, exist_ok=True)
        return self

    # ---------------------------------------------------------------- the lock
    def lock(self) -> "RunDir":
        """Take the run directory's lock (``filelock``: an OS lock, so one left by a killed process
        never blocks). Raises :class:`RunDirLocked` naming the holder."""
        from filelock import FileLock, Timeout

        self.path.mkdir(parents=True, exist_ok=True)
        lk = FileLock(str(self.path / LOCK_NAME), timeout=0)
        try:
            lk.acquire()
        except Timeout:
            try:
                owner = json.loads((self.path / LOCK_OWNER).read_text())
                who = f"pid {owner.get('pid')} on {owner.get('host')} since {owner.get('since')}"
            except (OSError, ValueError):
                who = "another process"
            raise RunDirLocked(f"{self.path} is in use by {who} (one run or resume at a time)") from None
        self._lock = lk
        import socket

        atomic_write_text(self.path / LOCK_OWNER, json.dumps(
            {"pid": os.getpid(), "host": socket.gethostname(), "since": now_utc()}))
        return self

    def unlock(self) -> None:
        if self._lock is not None:
            try:
                (self.path / LOCK_OWNER).unlink(missing_ok=True)
            finally:
                self._lock.release()
                self._lock = None

    def clean_temp(self) -> list[Path]:
        """Remove temp files of interrupted atomic writes (the caller holds the lock, so none is
        being written): ``.results.PID.tmp.parquet``, ``refs/.KEY.npz.PID.tmp``, ..."""
        out = remove_stray_temp(self.path)
        for d in (self.cells_dir, self.frames, self.refs):
            out += remove_stray_temp(d)
        return out

    # ---------------------------------------------------------------- manifest
    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def read_manifest(self) -> dict:
        try:
            return json.loads(self.manifest_path.read_text())
        except FileNotFoundError:
            return {}
        except ValueError as exc:
            raise RunDirError(f"{self.manifest_path}: not valid JSON ({exc})") from None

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

    # ---------------------------------------------------------------- results table
    def _records_frame(self):
        """The results table built from cells/*.json (the source of truth; results.parquet and
        .csv are its materialised copies)."""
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
        return df

    def write_results(self):
        """Materialise cells/*.json as results.parquet and results.csv (atomically)."""
        df = self._records_frame()
        tmp = self.path / f".results.{os.getpid()}.tmp.parquet"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.path / "results.parquet")
        tmp = self.path / f".results.{os.getpid()}.tmp.csv"
        df.to_csv(tmp, index=False)
        os.replace(tmp, self.path / "results.csv")
        self._df = None
        return df

    def results_stale(self) -> bool:
        """True when a cell record is newer than results.parquet (a run that was killed between
        its periodic table writes): readers then build the table from the records."""
        pq = self.path / "results.parquet"
        if not pq.is_file() or not self.cells_dir.is_dir():
            return False
        t = pq.stat().st_mtime_ns
        try:
            return any(p.stat().st_mtime_ns > t for p in self.cells_dir.glob("*.json"))
        except OSError:
            return True

    def table(self):
        """The results as a DataFrame: results.parquet, else results.csv, else cells/*.json (also
        when a record is newer than results.parquet: see :meth:`results_stale`).
        Raises :class:`RunDirError` for a directory without any, or an unreadable file."""
        if self._df is not None:
            return self._df
        import pandas as pd

        if not self.path.is_dir():
            raise RunDirError(f"run directory not found: {self.path}")
        pq, csv = self.path / "results.parquet", self.path / "results.csv"
        try:
            if self.results_stale():
                df = self._records_frame()
            elif pq.is_file():
                df = pd.read_parquet(pq)
            elif csv.is_file():
                df = pd.read_csv(csv)
            else:
                df = pd.DataFrame(self.read_records())
        except Exception as exc:  # pyarrow raises several types for a damaged file
            bad = pq if pq.is_file() else csv
            raise RunDirError(f"{bad}: unreadable ({type(exc).__name__}: {exc})") from None
        if df.empty:
            raise RunDirError(f"{self.path}: no results (results.parquet, results.csv or cells/)")
        self._df = df
        return df

    def rows(self) -> list[dict]:
        """Every row as a dict of plain values (NaN -> None; suite and settings_label filled)."""
        suite = self.read_manifest().get("suite", "")
        out = []
        for r in self.table().to_dict(orient="records"):
            r = {k: cell_value(v) for k, v in r.items()}
            if r.get("suite") is None:
                r["suite"] = suite
            r["settings_label"] = r.get("settings_label") or "default"
            out.append(r)
        return out

    def row(self, cell_id: str) -> dict:
        for r in self.rows():
            if r.get("cell_id") == cell_id:
                return r
        raise KeyError(f"{self.path}: no cell {cell_id!r}")

    # ---------------------------------------------------------------- frames
    def write_frame(self, cell_id: str, frame, *, maps: dict | None = None, exr: bool = False) -> dict[str, str]:
        """frames/CELL.npz (AOVs and the cell's metric maps), .png and with ``exr`` .exr; returns
        the row's path columns (relative to the run)."""
        from rastray.harness import images

        paths = images.save_frame(self.frames / cell_id, frame, maps=maps, exr=exr)
        return {k: f"frames/{v}" for k, v in paths.items()}

    def frame_maps(self, row_or_id) -> dict:
        """The cell's per-pixel metric maps against its Whitted reference (``flip``, ``ssim``),
        as the run stored them with the frame; {} for a frame stored without them."""
        from rastray.harness import images

        return self._read_frame_file(("maps", self.frame_path(row_or_id)), images.load_maps)

    def _read_frame_file(self, key: tuple, read):
        """``read(path)`` of a frame file, cached (32 entries); a damaged file is RunDirError."""
        if key not in self._frames:
            p = key[1]
            try:
                value = read(p)
            except FileNotFoundError:
                raise
            except Exception as exc:
                raise RunDirError(f"{p}: unreadable frame ({type(exc).__name__}: {exc})") from None
            if len(self._frames) > 32:
                self._frames.clear()
            self._frames[key] = value
        return self._frames[key]

    def frame_path(self, row_or_id) -> Path:
        row = self.row(row_or_id) if isinstance(row_or_id, str) else row_or_id
        rel = row.get("frame_path")
        if not rel:
            raise FileNotFoundError(f"{self.path}: cell {row.get('cell_id')} has no frame_path")
        return self.path / rel

    def frame(self, row_or_id):
        """The cell's Frame (``rastray.impls.base.Frame``) from frames/CELL.npz."""
        from rastray.impls.base import Frame

        def read(p):
            with np.load(p, allow_pickle=False) as z:
                return Frame(**{k: z[k] for k in ("rgb", "depth", "normal", "prim_id") if k in z.files})

        return self._read_frame_file(("frame", self.frame_path(row_or_id)), read)

    # ---------------------------------------------------------------- references
    def ref_path(self, ref_id_or_rel: str) -> Path:
        """refs/REF_ID.npz (or a path relative to the run, as the ``ref_path`` column holds)."""
        s = str(ref_id_or_rel)
        if "/" in s or s.endswith(".npz"):
            return self.path / s
        return self.refs / f"{s}.npz"

    def reference(self, ref_id_or_rel: str, *, key=None):
        """The reference, read and verified through the provider's codec. Raises
        ``FileNotFoundError`` (absent) or ``ReferenceCorrupt`` ("PATH: reason")."""
        p = self.ref_path(ref_id_or_rel)
        sig = file_version(p)
        if sig is None:
            self._refs.pop(p, None)
        hit = self._refs.get(p)
        # verified once per file version: a rewritten file (another size, time or inode) is
        # read and verified again
        if key is not None or hit is None or hit[0] != sig:
            from rastray.harness.refprovider import reference_provider

            ref = reference_provider().load(p, key=key)
            if len(self._refs) >= 16:
                self._refs.pop(next(iter(self._refs)))
            self._refs[p] = (sig, ref)
            return ref
        return hit[1]

    def place_reference(self, src: Path, ref_id: str) -> Path:
        """Copy a (verified) cached reference into refs/ (a copy, never a link)."""
        dst = self.ref_path(ref_id)
        copy_file(src, dst)
        self._refs.pop(dst, None)
        return dst

    def visibility_ref(self, row):
        """The visibility reference of the row's scene (None when the run has none)."""
        key = row.get("scene_key")
        cands = sorted(self.refs.glob(f"{key}-visibility-*.npz")) if key else []
        return self.reference(str(cands[0].relative_to(self.path))) if cands else None

    # ---------------------------------------------------------------- scenes and regions
    def scene(self, row):
        """The row's scene, rebuilt from its spec; None when that is impossible or the scene
        changed since the run (its key differs: regions of it would be wrong)."""
        key = row.get("scene_key")
        if key in self._scenes:
            return self._scenes[key]
        try:
            sc = build_scene(spec_from_row(row))
            if row.get("width") and row.get("height") and (
                    sc.camera.width, sc.camera.height) != (int(row["width"]), int(row["height"])):
                cam = sc.camera
                sc = sc.replace(camera=cam.replace(width=int(row["width"]), height=int(row["height"])))
            if key and sc.key != key:
                sc = None
        except Exception:
            sc = None
        self._scenes[key] = sc
        return sc

    def regions_path(self, scene_key: str) -> Path:
        return self.refs / f"{scene_key}{REGIONS_SUFFIX}"

    def write_regions(self, scene_key: str, masks: dict, notes: dict, *, source: str = "") -> Path:
        from rastray.harness import images

        head = {"scene_key": scene_key, "notes": notes, "source": source, "regions": sorted(masks)}
        arrays = {f"mask_{k}": np.asarray(v, dtype=bool) for k, v in masks.items()}
        arrays["header"] = np.frombuffer(json.dumps(head, sort_keys=True).encode(), dtype=np.uint8)
        p = self.regions_path(scene_key)
        images.write_npz(p, **arrays)
        self._regions.pop(scene_key, None)
        return p

    def regions(self, scene_key: str) -> tuple[dict, dict]:
        """(masks name -> bool (H, W), notes name -> why absent) of a scene, as the run stored
        them beside its references. Raises FileNotFoundError when the run stored none."""
        p = self.regions_path(scene_key)
        sig = file_version(p)
        if sig is None:
            self._regions.pop(scene_key, None)
            raise FileNotFoundError(f"{p}: no region masks stored")
        if self._regions.get(scene_key, (None,))[0] != sig:  # read again when rewritten
            try:
                with np.load(p, allow_pickle=False) as z:
                    head = json.loads(bytes(z["header"]).decode())
                    masks = {k[5:]: z[k].astype(bool) for k in z.files if k.startswith("mask_")}
            except FileNotFoundError:
                raise
            except Exception as exc:
                raise RunDirError(f"{p}: unreadable region masks ({type(exc).__name__}: {exc})") from None
            if head.get("scene_key") != scene_key:
                raise RunDirError(f"{p}: holds the regions of scene {head.get('scene_key')!r}")
            self._regions[scene_key] = (sig, (masks, dict(head.get("notes") or {})))
        return self._regions[scene_key][1]

    def masks(self, row, shape=None) -> dict:
        """The row's region masks (``regions(scene_key)``), those of ``shape`` only if given; for
        a run that stored none, computed here from the visibility reference and the scene."""
        key = row.get("scene_key")
        try:
            masks = self.regions(key)[0]
        except FileNotFoundError:
            from rastray.harness.regions import region_masks

            masks = self._computed_masks.get(key)
            if masks is None:
                vis = self.visibility_ref(row)
                if vis is None and row.get("ref_path"):
                    vis = self.reference(row["ref_path"])
                masks = region_masks(vis.frame, self.scene(row))[0] if vis is not None else {}
                self._computed_masks[key] = masks
        if shape is None:
            return dict(masks)
        return {k: v for k, v in masks.items() if v.shape == tuple(shape)}


def file_version(path: Path):
    """(size, mtime, inode) of a file, None when absent: what the caches of a RunDir compare to
    read a rewritten file again."""
    try:
        st = Path(path).stat()
    except FileNotFoundError:
        return None
    return (st.st_size, st.st_mtime_ns, st.st_ino)


def move_aside(path: Path) -> Path:
    """Rename ``path`` to ``NAME.corrupt-UTCSTAMP`` beside it (kept as evidence, never deleted)."""
    path = Path(path)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    dst = path.with_name(f"{path.name}.corrupt-{stamp}")
    n = 1
    while dst.exists():
        dst = path.with_name(f"{path.name}.corrupt-{stamp}-{n}")
        n += 1
    os.replace(path, dst)
    return dst
