"""The headless OpenGL context: EGL (no X server), OpenGL 3.3 core or newer, through moderngl.

``probe()`` answers once per process whether a context can be made here, and why not (moderngl
missing, no EGL library, no GL 3.3 driver); the renderer reports that as ``unavailable``.
"""
from __future__ import annotations

_PROBE: tuple[bool, str] | None = None


def create_context():
    """A new standalone EGL context (GL >= 3.3 core); the caller releases it."""
    import moderngl

    return moderngl.create_standalone_context(backend="egl", require=330)


def probe() -> tuple[bool, str]:
    """(True, 'renderer, version') when an EGL context can be created, else (False, reason)."""
    global _PROBE
    if _PROBE is None:
        try:
            import moderngl  # noqa: F401
        except Exception as exc:
            _PROBE = (False, f"moderngl not importable: {type(exc).__name__}: {exc}")
            return _PROBE
        try:
            ctx = create_context()
            info = f"{ctx.info['GL_RENDERER']}, GL {ctx.info['GL_VERSION']}"
            ctx.release()
            _PROBE = (True, info)
        except Exception as exc:
            msg = " ".join(str(exc).split())[:200]
            _PROBE = (False, f"no headless OpenGL 3.3 context via EGL ({type(exc).__name__}: {msg}); "
                             "install Mesa's EGL (libegl1, libgl1-mesa-dri)")
    return _PROBE
