"""Wavefront OBJ, read strictly: every reference checked, polygons triangulated properly.

trimesh reads OBJ leniently, which hides broken files: a file cut short loads the faces whose
vertices survived and drops the rest, texture-coordinate and normal references beyond the file
are ignored, and polygons are cut into a fan (wrong for concave ones). This reader is the
loader's for ``.obj``; it raises :class:`SceneError` naming the file, the field and the line.

Read: ``v x y z`` (``v x y z w`` divides by w; ``v x y z r g b`` adds a vertex colour, taken
as sRGB and decoded to linear like 8-bit colours), ``vt u [v [w]]``, ``vn x y z`` and
``f`` with corners ``v``, ``v/vt``, ``v//vn``, ``v/vt/vn`` (1-based; negative counts back from
the last element read so far). Faces of more than 3 corners are ear-clipped in their plane
(rastray.scenes.polygon). Every other statement (o, g, s, usemtl, mtllib, l, p ...) is ignored.
Uvs (normals) are kept when every face corner has them; a vertex is then one (v, vt, vn)
combination, in the order first used. Without them the file's vertices are kept as they are.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import SceneError
from .polygon import triangulate


def _floats(words, line_no: int, what: str, src: str, field: str) -> list[float]:
    try:
        vals = [float(w) for w in words]
    except ValueError as exc:
        raise SceneError(f"line {line_no}: cannot read {what} {' '.join(words)!r} as numbers",
                         source=src, field=field) from exc
    bad = [v for v in vals if not math.isfinite(v)]
    if bad:
        raise SceneError(f"line {line_no}: non-finite value {bad[0]} in {what}", source=src,
                         field=field)
    return vals


def _ref(word: str, count: int, line_no: int, kind: str, src: str, field: str) -> int:
    """0-based index of a 1-based (or negative, relative) OBJ reference; checked against count."""
    try:
        k = int(word)
    except ValueError as exc:
        raise SceneError(f"line {line_no}: cannot read {kind} index {word!r}", source=src,
                         field=field) from exc
    i = k - 1 if k > 0 else count + k
    if k == 0 or not 0 <= i < count:
        hint = " (file truncated?)" if k > count else ""
        raise SceneError(f"line {line_no}: {kind} index {k} out of range: the file has {count} "
                         f"{kind}{'' if count == 1 else 's'} before this line{hint}",
                         source=src, field=field)
    return i


def read_obj(path) -> dict:
    """positions, indices, and normals / uvs / colors (or None) of an OBJ file, as arrays."""
    src = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise SceneError(f"not a text OBJ file ({exc})", source=src, field="file") from exc
    v, colors, vt, vn = [], [], [], []
    faces: list[tuple[int, list[tuple[int, int, int]]]] = []  # (line, corners (v, vt, vn))
    pending = ""
    for line_no, raw in enumerate(text.splitlines(), 1):
        line = pending + raw.split("#", 1)[0]
        if line.rstrip().endswith("\\"):
            pending = line.rstrip()[:-1] + " "
            continue
        pending = ""
        words = line.split()
        if not words:
            continue
        key, args = words[0], words[1:]
        if key == "v":
            if len(args) not in (3, 4, 6):
                raise SceneError(f"line {line_no}: a vertex needs 3 numbers (4 with w, 6 with a "
                                 f"colour), got {len(args)}{' (file truncated?)' if len(args) < 3 else ''}",
                                 source=src, field="positions")
            vals = _floats(args, line_no, "vertex", src, "positions")
            if len(vals) == 4:
                if vals[3] == 0:
                    raise SceneError(f"line {line_no}: vertex weight w is 0", source=src,
                                     field="positions")
                vals = [x / vals[3] for x in vals[:3]]
            v.append(vals[:3])
            colors.append(vals[3:6] if len(vals) == 6 else None)
        elif key == "vt":
            if not 1 <= len(args) <= 3:
                raise SceneError(f"line {line_no}: a texture coordinate needs 1 to 3 numbers, "
                                 f"got {len(args)}", source=src, field="uvs")
            vals = _floats(args, line_no, "texture coordinate", src, "uvs")
            vt.append((vals + [0.0])[:2])
        elif key == "vn":
            if len(args) != 3:
                raise SceneError(f"line {line_no}: a normal needs 3 numbers, got {len(args)}",
                                 source=src, field="normals")
            vn.append(_floats(args, line_no, "normal", src, "normals"))
        elif key == "f":
            if len(args) < 3:
                raise SceneError(f"line {line_no}: a face needs 3 or more corners, got "
                                 f"{len(args)} (file truncated?)", source=src, field="indices")
            corners = []
            for w in args:
                parts = w.split("/")
                if len(parts) > 3 or not parts[0]:
                    raise SceneError(f"line {line_no}: cannot read face corner {w!r}",
                                     source=src, field="indices")
                vi = _ref(parts[0], len(v), line_no, "vertex", src, "indices")
                ti = (_ref(parts[1], len(vt), line_no, "texture coordinate", src, "uvs")
                      if len(parts) > 1 and parts[1] else -1)
                ni = (_ref(parts[2], len(vn), line_no, "normal", src, "normals")
                      if len(parts) > 2 and parts[2] else -1)
                corners.append((vi, ti, ni))
            faces.append((line_no, corners))
    if pending:
        raise SceneError("the file ends inside a continued line (file truncated?)", source=src,
                         field="file")
    if not faces:
        raise SceneError("mesh file has no triangles (no faces)", source=src, field="indices")
    positions = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    all_corners = [c for _, cs in faces for c in cs]
    use_uv = all(c[1] >= 0 for c in all_corners)
    use_n = all(c[2] >= 0 for c in all_corners)
    has_colors = bool(v) and all(c is not None for c in colors)
    if use_uv or use_n:
        key_of = {}
        for _, cs in faces:
            for vi, ti, ni in cs:
                key_of.setdefault((vi, ti if use_uv else -1, ni if use_n else -1), len(key_of))
        keys = np.asarray(list(key_of), dtype=np.int64)
        vert = keys[:, 0]

        def corner(c):
            return key_of[(c[0], c[1] if use_uv else -1, c[2] if use_n else -1)]
    else:
        key_of, vert = None, np.arange(len(positions))

        def corner(c):
            return c[0]
    tris = []
    for _, cs in faces:
        ids = [corner(c) for c in cs]
        if len(cs) == 3:
            tris.append(ids)
        else:
            pts = positions[[c[0] for c in cs]]
            tris.extend([ids[a], ids[b], ids[c]] for a, b, c in triangulate(pts))
    out = {"positions": positions[vert], "indices": np.asarray(tris, dtype=np.int64),
           "uvs": None, "normals": None, "colors": None}
    if use_uv:
        out["uvs"] = np.asarray(vt, dtype=np.float64)[keys[:, 1]]
    if use_n:
        out["normals"] = np.asarray(vn, dtype=np.float64)[keys[:, 2]]
    if has_colors:
        from .texture import srgb_to_linear

        out["colors"] = srgb_to_linear(np.clip(np.asarray(colors, np.float64), 0, 1))[vert]
    return out
