"""Pictures for the report grid: tone-mapped frames, absolute-error heatmaps, FLIP maps.

Every frame is shown through ``rastray.harness.images.tonemap`` (the one operator rastray uses
everywhere). Error heatmaps use one matplotlib colormap with a scale shared by the renderers of a
scene, so two heatmaps side by side compare. FLIP (flip-evaluator) runs on the tone-mapped LDR
images; its inputs are validated first because bad input can end the process.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

HEATMAP = "inferno"


def tonemap(rgb: np.ndarray) -> np.ndarray:
    from rastray.harness.images import tonemap as _tm

    return _tm(rgb)


def abs_error(ref_rgb: np.ndarray, test_rgb: np.ndarray) -> np.ndarray:
    """Per-pixel mean absolute error over the channels, on linear radiance (H, W) float64."""
    ref = np.asarray(ref_rgb, dtype=np.float64)
    test = np.nan_to_num(np.asarray(test_rgb, dtype=np.float64), nan=1e3, posinf=1e3, neginf=1e3)
    if ref.shape != test.shape:
        raise ValueError(f"abs_error: shapes differ, reference {ref.shape} vs test {test.shape}")
    return np.abs(ref - test).mean(axis=-1)


def heatmap(err: np.ndarray, vmax: float) -> np.ndarray:
    """uint8 RGB of ``err`` / ``vmax`` through the colormap (0 black-ish, vmax bright)."""
    from matplotlib import colormaps

    x = np.clip(np.asarray(err, dtype=np.float64) / (vmax if vmax > 0 else 1.0), 0, 1)
    return (colormaps[HEATMAP](x)[..., :3] * 255 + 0.5).astype(np.uint8)


def colorbar_png(vmax: float, label: str = "|error|") -> bytes:
    """A small horizontal colour bar as PNG bytes (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.cm import ScalarMappable

    fig, ax = plt.subplots(figsize=(3.6, 0.75), dpi=100)
    fig.subplots_adjust(bottom=0.62, top=0.92, left=0.05, right=0.95)
    fig.colorbar(ScalarMappable(norm=Normalize(0, vmax or 1.0), cmap=HEATMAP), cax=ax,
                 orientation="horizontal")
    ax.tick_params(labelsize=7)
    ax.set_xlabel(label, fontsize=7, labelpad=1)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def flip_map(ref_rgb: np.ndarray, test_rgb: np.ndarray, *, emap: np.ndarray | None = None
             ) -> tuple[np.ndarray, float]:
    """(uint8 magma FLIP map, mean FLIP): the same LDR-FLIP as the results' ``flip`` column
    (``rastray.harness.metrics.flip`` on float sRGB), so the page and the table show one number.
    ``emap``: the error map the run stored with the frame (frames/CELL.npz ``map_flip``), used
    instead of computing FLIP again when its shape fits. Raises ValueError on input
    flip-evaluator could choke on."""
    from matplotlib import colormaps

    from rastray.harness.metrics import flip

    if emap is not None and emap.shape == np.shape(test_rgb)[:2]:
        mean = float(np.mean(emap))
    else:
        mean, emap = flip(ref_rgb, test_rgb, mode="ldr", full=True)
    rgb = colormaps["magma"](np.clip(np.nan_to_num(emap, nan=1.0), 0, 1))[..., :3]
    return (rgb * 255 + 0.5).astype(np.uint8), float(mean)


def save_png(path: Path, img: np.ndarray) -> None:
    from rastray.harness.images import write_png

    write_png(path, np.ascontiguousarray(img))
