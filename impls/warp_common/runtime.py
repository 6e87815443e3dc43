"""Warp start-up, once per process and quiet: the one place every Warp user initialises it."""
from __future__ import annotations

_READY = False

# Nothing here is differentiated: skipping the adjoint code halves the cold compile time.
NO_ADJOINT = {"enable_backward": False}


def init() -> None:
    """``wp.init()`` once, without the banner or a "Module ... load" line per kernel.

    Warp >= 1.19 logs every module load at INFO and ``wp.config.quiet`` no longer silences the
    banner; ``log_level = LOG_WARNING`` does (DESIGN.md). The "CUDA driver not found" line comes
    from native code regardless."""
    global _READY
    if _READY:
        return
    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    _READY = True
