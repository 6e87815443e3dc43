"""The reference as the harness sees it: a provider asked for by role, never by name (issue 11.4).

The interface (``rastray.impls.base.reference_provider``)::

    p = reference_provider(role="reference")
    p.name, p.default_max_depth
    p.identity() -> dict                      # includes source_sha256 of the reference's source
    p.render(scene, mode, spp=1, *, max_depth=None, seed=0) -> Reference
                                              # .mode .spp .frame .uv .variance .meta
    p.save(ref, path, *, key)                 # one file carrying its key and a checksum
    p.load(path, *, key=None) -> Reference    # verified; ReferenceCorrupt("PATH: reason")

Everything in ``rastray.harness`` and ``rastray.reports`` goes through this module; it names no
reference implementation (the provider registered for the role answers).
"""
from __future__ import annotations

import json


def key_json(key) -> str:
    """A cache key as canonical JSON (its hash names the cache file)."""
    return json.dumps(key, sort_keys=True, default=str)


# The registered provider (entry point group ``rastray.references``), asked for by role.
from rastray.impls.base import ReferenceCorrupt, reference_provider  # noqa: E402,F401


def reference_meta(meta: dict | None) -> dict:
    """The trust fields a row copies from a reference's meta (NaN/True/'' where it has none)."""
    m = meta or {}
    agree = m.get("abs_agreement")
    try:
        agree = float(agree) if agree is not None else float("nan")
    except (TypeError, ValueError):
        agree = float("nan")
    trusted = m.get("trusted")
    return {"ref_abs_agreement": agree, "ref_trusted": True if trusted is None else bool(trusted),
            "ref_untrusted_reason": str(m.get("untrusted_reason") or "")}
