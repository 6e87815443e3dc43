"""Image files: one tone-mapping operator for every preview, EXR for linear data, npz for frames.

``tonemap`` is the only operator rastray shows images with (previews, report grids, FLIP LDR):
clip linear radiance to [0, 1], then the sRGB transfer function, then 8 bits.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0, posinf=1.0, neginf=0.0), 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def tonemap(rgb: np.ndarray) -> np.ndarray:
    """Linear radiance (H, W, 3) -> uint8 sRGB (H, W, 3). NaN shows black, +inf white."""
    return np.round(linear_to_srgb(rgb) * 255.0).astype(np.uint8)


def _atomic_path(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")


def write_png(path, img: np.ndarray, *, compress_level: int = 6) -> None:
    """Write uint8 (H, W[, 3]) as PNG, atomically, metadata-free (bit-identical reruns); zlib
    ``compress_level`` 1 for files on a run's critical path, 6 (PIL's default) for reports."""
    from PIL import Image

    path = Path(path)
    tmp = _atomic_path(path)
    Image.fromarray(np.ascontiguousarray(img)).save(tmp, format="PNG", optimize=False,
                                                    compress_level=int(compress_level))
    os.replace(tmp, path)


def write_preview(path, rgb: np.ndarray, *, compress_level: int = 1) -> None:
    write_png(path, tonemap(rgb), compress_level=compress_level)


def depth_preview(depth: np.ndarray) -> np.ndarray:
    """Depth as grey uint8 (near bright), misses black."""
    d = np.asarray(depth, dtype=np.float64)
    hit = np.isfinite(d)
    out = np.zeros(d.shape, dtype=np.uint8)
    if hit.any():
        lo, hi = d[hit].min(), d[hit].max()
        out[hit] = np.round(255 * (1 - (d[hit] - lo) / ((hi - lo) or 1)) * 0.8 + 0.2 * 255).astype(np.uint8)
    return out


def write_exr(path, rgb: np.ndarray, depth: np.ndarray | None = None) -> None:
    """Linear float32 RGB (+ Z) as OpenEXR (ZIP compression), atomically."""
    import OpenEXR

    path = Path(path)
    tmp = _atomic_path(path)
    channels = {"RGB": np.ascontiguousarray(rgb, dtype=np.float32)}
    if depth is not None:
        channels["Z"] = np.ascontiguousarray(depth, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(str(tmp))
    os.replace(tmp, path)


def read_exr(path) -> dict[str, np.ndarray]:
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        return {k: np.array(v.pixels) for k, v in f.channels().items()}


#: zlib level of frame files: 1 writes 512 px frames ~1.5x faster than numpy's default (6) for
#: 3 % more bytes (float radiance compresses little at any level)
NPZ_LEVEL = 1


def write_npz(path, *, level: int = NPZ_LEVEL, **arrays) -> None:
    """``np.savez_compressed``'s format (np.load reads it) at zlib ``level``, atomically."""
    import zipfile

    path = Path(path)
    tmp = _atomic_path(path)
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for k, v in arrays.items():
            if v is None:
                continue
            with zf.open(f"{k}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(v), allow_pickle=False)
    os.replace(tmp, path)


#: per-pixel metric maps stored in a frame's npz beside its AOVs (``map_flip``, ``map_ssim``)
MAP_PREFIX = "map_"


def save_frame(stem, frame, *, maps: dict | None = None, exr: bool = False) -> dict[str, str]:
    """frames/STEM.npz (all AOVs, plus the cell's metric ``maps`` as ``map_NAME``), .png
    (tone-mapped, or depth if no rgb) and, with ``exr``, .exr (linear rgb + depth for image
    viewers; ``rastray run --exr``)."""
    stem = Path(stem)
    arrays = frame.arrays()
    for k, v in (maps or {}).items():
        arrays[f"{MAP_PREFIX}{k}"] = np.asarray(v, dtype=np.float32)
    write_npz(stem.with_suffix(".npz"), **arrays)
    out = {"frame_path": stem.with_suffix(".npz").name}
    if frame.rgb is not None:
        if exr:
            write_exr(stem.with_suffix(".exr"), frame.rgb, frame.depth)
        write_preview(stem.with_suffix(".png"), frame.rgb)
        out["png_path"] = stem.with_suffix(".png").name
    elif frame.depth is not None:
        write_png(stem.with_suffix(".png"), depth_preview(frame.depth), compress_level=1)
        out["png_path"] = stem.with_suffix(".png").name
    return out


def load_maps(path) -> dict[str, np.ndarray]:
    """The metric maps stored in a frame's npz ({} for frames written without them)."""
    with np.load(path, allow_pickle=False) as z:
        return {k[len(MAP_PREFIX):]: z[k] for k in z.files if k.startswith(MAP_PREFIX)}


def load_frame(path):
    from rastray.impls.base import Frame

    with np.load(path) as z:
        return Frame(**{k: z[k] for k in ("rgb", "depth", "normal", "prim_id") if k in z.files})
