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


def write_png(path, img: np.ndarray) -> None:
    """Write uint8 (H, W[, 3]) as PNG, atomically, metadata-free (bit-identical reruns)."""
    from PIL import Image

    path = Path(path)
    tmp = _atomic_path(path)
    Image.fromarray(np.ascontiguousarray(img)).save(tmp, format="PNG", optimize=False)
    os.replace(tmp, path)


def write_preview(path, rgb: np.ndarray) -> None:
    write_png(path, tonemap(rgb))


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


def write_npz(path, **arrays) -> None:
    path = Path(path)
    tmp = _atomic_path(path)
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **{k: v for k, v in arrays.items() if v is not None})
    os.replace(tmp, path)


def save_frame(stem, frame) -> dict[str, str]:
    """frames/STEM.npz (all AOVs), .exr (rgb + depth) and .png (tone-mapped, or depth if no rgb)."""
    stem = Path(stem)
    arrays = frame.arrays()
    write_npz(stem.with_suffix(".npz"), **arrays)
    out = {"frame_path": stem.with_suffix(".npz").name}
    if frame.rgb is not None:
        write_exr(stem.with_suffix(".exr"), frame.rgb, frame.depth)
        write_preview(stem.with_suffix(".png"), frame.rgb)
        out["png_path"] = stem.with_suffix(".png").name
    elif frame.depth is not None:
        write_png(stem.with_suffix(".png"), depth_preview(frame.depth))
        out["png_path"] = stem.with_suffix(".png").name
    return out


def load_frame(path):
    from rastray.impls.base import Frame

    with np.load(path) as z:
        return Frame(**{k: z[k] for k in ("rgb", "depth", "normal", "prim_id") if k in z.files})
