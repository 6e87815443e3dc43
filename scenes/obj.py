"""Wavefront OBJ, read strictly: every reference checked, polygons triangulated properly.

trimesh reads OBJ leniently, which hides broken files: a file cut short loads the faces whose
vertices survived and drops the rest, texture-coordinate and normal references beyond the file
are ignored, and polygons are cut into a fan (wrong for concave ones). This reader is the
loader's for ``.obj``; it raises :class:`SceneError` naming the file, the field and the line.

Read: ``v x y z`` (``v x y z w`` divides by w; ``v x y z r g b`` adds a vertex colour, taken
as sRGB and decoded to linear like 8-bit colours), ``vt u [v [w]]``, ``vn x y z`` and
``f`` with corners ``v``, ``v/vt``, ``v//vn``, ``v/vt/vn`` (1-based, up to the file's count;
negative counts back from the last element before the face). Quads are split along the diagonal
that lies inside them; larger polygons are ear-clipped in their plane (rastray.scenes.polygon).
Every other statement (o, g, s, usemtl, mtllib, l, p ...) is ignored. Uvs (normals) are kept
when every face corner has them; a vertex is then one (v, vt, vn) combination, in the order
first used. Without them the file's vertices are kept as they are.

One Python pass sorts the lines by statement; numbers, references and triangles are then
converted and checked with numpy (a line-by-line parser took 9x trimesh's time).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import SceneError
from .polygon import triangulate


class _Rows:
    """The lines of one statement (``v``, ``vt`` ...): their words after the keyword, line numbers."""

    def __init__(self):
        self.words: list[list[str]] = []
        self.lines: list[int] = []

    def __len__(self):
        return len(self.words)


def _floats(rows: _Rows, counts: tuple, what: str, src: str, field: str) -> list[np.ndarray]:
    """Each row as float64 numbers (rows of every length in ``counts`` allowed), finite."""
    lens = np.fromiter(map(len, rows.words), np.int64, len(rows))
    bad = ~np.isin(lens, counts)
    if bad.any():
        i = int(np.argmax(bad))
        raise SceneError(f"line {rows.lines[i]}: {what} needs {' or '.join(map(str, counts))} "
                         f"numbers, got {int(lens[i])}"
                         f"{' (file truncated?)' if lens[i] < min(counts) else ''}",
                         source=src, field=field)
    out = []
    for n in sorted(set(lens.tolist())):
        sel = np.flatnonzero(lens == n)
        try:
            arr = np.array([rows.words[i] for i in sel], dtype=np.float64).reshape(len(sel), n)
        except ValueError:
            for i in sel:  # the slow path, only to name the line
                try:
                    [float(w) for w in rows.words[i]]
                except ValueError:
                    raise SceneError(f"line {rows.lines[i]}: cannot read {what} "
                                     f"{' '.join(rows.words[i])!r} as numbers", source=src,
                                     field=field) from None
            raise
        if not np.isfinite(arr).all():
            i = sel[int(np.argmax(~np.isfinite(arr).all(axis=1)))]
            raise SceneError(f"line {rows.lines[i]}: non-finite value in {what} "
                             f"{' '.join(rows.words[i])!r}", source=src, field=field)
        out.append((sel, arr))
    return out


def _refs(words: list[str], present: np.ndarray, before: np.ndarray, total: int,
          corner_line: np.ndarray, kind: str, src: str, field: str) -> np.ndarray:
    """0-based indices of OBJ references (``words`` where ``present``), checked: 1..total, or
    negative back from ``before`` (the count read before the face's line)."""
    vals = np.zeros(len(words), dtype=np.int64)
    idx = np.flatnonzero(present)
    try:
        vals[idx] = np.array([words[i] for i in idx], dtype=np.int64) if len(idx) else []
    except (ValueError, OverflowError):
        for i in idx:
            try:
                int(words[i])
            except ValueError:
                raise SceneError(f"line {corner_line[i]}: cannot read {kind} index {words[i]!r}",
                                 source=src, field=field) from None
        raise
    out = np.where(vals > 0, vals - 1, before + vals)
    bad = present & ((vals == 0) | (out < 0) | (out >= np.where(vals > 0, total, before)))
    if bad.any():
        i = int(np.argmax(bad))
        k = int(vals[i])
        n = total if k > 0 else int(before[i])
        hint = " (file truncated?)" if k > total else ""
        raise SceneError(f"line {corner_line[i]}: {kind} index {k} out of range: the file has {n} "
                         f"{kind}{'' if n == 1 else 's'}{'' if k > 0 else ' before this line'}"
                         f"{hint}", source=src, field=field)
    return np.where(present, out, -1)


def read_obj(path) -> dict:
    """positions, indices, and normals / uvs / colors (or None) of an OBJ file, as arrays."""
    src = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise SceneError(f"not a text OBJ file ({exc})", source=src, field="file") from exc
    if text.rstrip().endswith("\\"):
        raise SceneError("the file ends inside a continued line (file truncated?)", source=src,
                         field="file")
    if "\\\n" in text or "\\\r" in text:  # continued lines (rare): joined, line numbers kept
        text = text.replace("\\\r\n", " \r\n").replace("\\\n", " \n")
    rows = {"v": _Rows(), "vt": _Rows(), "vn": _Rows(), "f": _Rows()}
    for no, line in enumerate(text.splitlines(), 1):
        if "#" in line:
            line = line.split("#", 1)[0]
        words = line.split()
        if words and words[0] in rows:
            r = rows[words[0]]
            r.words.append(words[1:])
            r.lines.append(no)
    v, vt, vn, f = rows["v"], rows["vt"], rows["vn"], rows["f"]
    if not len(f):
        raise SceneError("mesh file has no triangles (no faces)", source=src, field="indices")

    positions = np.zeros((len(v), 3))
    colors = np.zeros((len(v), 3))
    with_color = np.zeros(len(v), dtype=bool)
    for sel, arr in _floats(v, (3, 4, 6), "a vertex", src, "positions"):
        if arr.shape[1] == 4:
            if (arr[:, 3] == 0).any():
                i = sel[int(np.argmax(arr[:, 3] == 0))]
                raise SceneError(f"line {v.lines[i]}: vertex weight w is 0", source=src,
                                 field="positions")
            arr = arr[:, :3] / arr[:, 3:]
        positions[sel] = arr[:, :3]
        if arr.shape[1] == 6:
            colors[sel] = arr[:, 3:]
            with_color[sel] = True
    uvs = np.zeros((len(vt), 2))
    for sel, arr in _floats(vt, (1, 2, 3), "a texture coordinate", src, "uvs"):
        uvs[sel, :min(2, arr.shape[1])] = arr[:, :2]
    normals = np.zeros((len(vn), 3))
    for sel, arr in _floats(vn, (3,), "a normal", src, "normals"):
        normals[sel] = arr

    sizes = np.fromiter(map(len, f.words), np.int64, len(f))
    if (sizes < 3).any():
        i = int(np.argmax(sizes < 3))
        raise SceneError(f"line {f.lines[i]}: a face needs 3 or more corners, got {int(sizes[i])}"
                         " (file truncated?)", source=src, field="indices")
    corner_line = np.repeat(np.asarray(f.lines), sizes)
    cols, present = _corner_columns([c for w in f.words for c in w], corner_line, src)
    has_t, has_n = present[1], present[2]
    before = {k: np.searchsorted(np.asarray(rows[k].lines, dtype=np.int64), corner_line)
              for k in ("v", "vt", "vn")}
    vi = _refs(cols[0], present[0], before["v"], len(v), corner_line, "vertex", src, "indices")
    ti = _refs(cols[1], has_t, before["vt"], len(vt), corner_line, "texture coordinate", src, "uvs")
    ni = _refs(cols[2], has_n, before["vn"], len(vn), corner_line, "normal", src, "normals")
    use_uv, use_n = bool(has_t.all()), bool(has_n.all())

    if use_uv or use_n:  # a vertex per (v, vt, vn) combination, in the order first used
        keys = np.stack([vi, ti if use_uv else np.zeros_like(vi), ni if use_n else np.zeros_like(vi)], 1)
        dims = (len(v) + 1, len(vt) + 1, len(vn) + 1)
        if dims[0] * dims[1] * dims[2] < 2 ** 62:  # one integer per combination: a fast 1-D unique
            _, first, inverse = np.unique(np.ravel_multi_index(keys.T, dims), return_index=True,
                                          return_inverse=True)
        else:
            _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        corner = rank[inverse.reshape(-1)]
        combos = keys[first[order]]
        vert = combos[:, 0]
    else:
        corner, vert = vi, np.arange(len(v))

    tris = _triangles(sizes, corner, positions[vi])
    out = {"positions": positions[vert], "indices": tris, "uvs": None, "normals": None,
           "colors": None}
    if use_uv:
        out["uvs"] = uvs[combos[:, 1]]
    if use_n:
        out["normals"] = normals[combos[:, 2]]
    if len(v) and with_color.all():
        from .texture import srgb_to_linear

        out["colors"] = srgb_to_linear(np.clip(colors, 0, 1))[vert]
    return out


def _corner_columns(corners: list[str], corner_line: np.ndarray, src: str):
    """The v, vt and vn words of every face corner (``""`` where absent) and masks of presence.

    Files use one corner form throughout (``v``, ``v/vt``, ``v/vt/vn`` or ``v//vn``): numpy's
    string ufuncs check that every corner has that form's slashes, and the fields come from one
    split of the joined text (an empty field then shows as a token too few, and the corners are
    read one by one instead). Mixed files are read corner by corner."""
    n = len(corners)
    arr = np.array(corners)
    slashes, doubles = np.strings.count(arr, "/"), np.strings.count(arr, "//")
    k, d = int(slashes[0]), int(doubles[0])
    forms = {(0, 0): (1, (0, None, None)), (1, 0): (2, (0, 1, None)),
             (2, 0): (3, (0, 1, 2)), (2, 1): (2, (0, None, 1))}
    if (k, d) in forms and (slashes == k).all() and (doubles == d).all():
        width, where = forms[k, d]
        text = " ".join(corners)
        tokens = (text.replace("//", " ") if d else text.replace("/", " ")).split()
        if len(tokens) == n * width:
            cols = [tokens[c::width] if c is not None else [""] * n for c in where]
            present = [np.full(n, c is not None) for c in where]
            return cols, present
    parts = [c.split("/") for c in corners]
    bad = [len(p) > 3 or not p[0] for p in parts]
    if any(bad):
        i = bad.index(True)
        raise SceneError(f"line {corner_line[i]}: cannot read face corner {corners[i]!r}",
                         source=src, field="indices")
    cols = [[p[j] if len(p) > j else "" for p in parts] for j in range(3)]
    return cols, [np.array([bool(x) for x in col], dtype=bool) for col in cols]


def _triangles(sizes: np.ndarray, corner: np.ndarray, corner_pos: np.ndarray) -> np.ndarray:
    """(T, 3) triangles of faces of ``sizes`` corners (ids ``corner``, positions ``corner_pos``
    in face order), the file's face order and winding kept."""
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    toff = np.concatenate([[0], np.cumsum(sizes - 2)[:-1]])
    out = np.empty((int((sizes - 2).sum()), 3), dtype=np.int64)
    tri = np.flatnonzero(sizes == 3)
    out[toff[tri]] = corner[start[tri, None] + np.arange(3)]
    quad = np.flatnonzero(sizes == 4)
    if len(quad):
        c = corner[start[quad, None] + np.arange(4)]
        p = corner_pos[start[quad, None] + np.arange(4)]  # (Q, 4, 3)
        q, r = p, np.roll(p, -1, axis=1)
        n = np.stack([np.sum((q[..., 1] - r[..., 1]) * (q[..., 2] + r[..., 2]), 1),
                      np.sum((q[..., 2] - r[..., 2]) * (q[..., 0] + r[..., 0]), 1),
                      np.sum((q[..., 0] - r[..., 0]) * (q[..., 1] + r[..., 1]), 1)], 1)

        def facing(a, b, d):  # triangle (a, b, d) of each quad winds like the quad
            return np.einsum("ij,ij->i", np.cross(p[:, b] - p[:, a], p[:, d] - p[:, a]), n) > 0

        # the 0-2 diagonal when it lies inside the quad, else 1-3 (inside for any simple quad)
        use02 = (facing(0, 1, 2) & facing(0, 2, 3)) | ~(facing(1, 2, 3) & facing(1, 3, 0))
        a = np.where(use02[:, None], c[:, [0, 1, 2]], c[:, [1, 2, 3]])
        b = np.where(use02[:, None], c[:, [0, 2, 3]], c[:, [1, 3, 0]])
        out[toff[quad]] = a
        out[toff[quad] + 1] = b
    for i in np.flatnonzero(sizes > 4):
        ids = corner[start[i]:start[i] + sizes[i]]
        for k, (x, y, z) in enumerate(triangulate(corner_pos[start[i]:start[i] + sizes[i]])):
            out[toff[i] + k] = (ids[x], ids[y], ids[z])
    return out

