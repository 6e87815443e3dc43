"""Gate outputs: the verdicts grouped per cell, one-line texts, Markdown, JUnit XML, the
append-only ``gates.parquet``, and the baseline update."""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

from .evaluate import exit_code
from .rules import _RANK, STATUSES, Thresholds, Verdict, _fmt

def _excess(v: Verdict) -> float:
    """How far past its limit a verdict is (relative), for ordering worst first."""
    if math.isnan(v.value) or math.isnan(v.limit):
        return 0.0
    return abs(v.value - v.limit) / (abs(v.limit) + 1e-12) if v.status in ("fail", "warn") else 0.0


def by_cell(verdicts: list[Verdict]) -> list[tuple[str, list[Verdict]]]:
    """Verdicts grouped per cell, worst cell first (status, then how far past the limit)."""
    groups: dict[str, list[Verdict]] = {}
    for v in verdicts:
        groups.setdefault(v.cell_id, []).append(v)
    def key(item):
        vs = item[1]
        return (-max(_RANK[v.status] for v in vs), -max(_excess(v) for v in vs), item[0])
    return sorted(groups.items(), key=key)


def cell_status(vs: list[Verdict]) -> str:
    worst = max(vs, key=lambda v: _RANK[v.status]).status
    if worst == "skipped" and any(v.status == "pass" for v in vs):
        return "pass"
    return worst


def _metric_at(v) -> str:
    """'metric@region', once (metrics computed per region already carry it)."""
    m = v.metric or "-"
    return m if m.endswith(f"@{v.region}") else f"{m}@{v.region}"


def verdict_line(v: Verdict) -> str:
    side = ""
    if v.status in ("fail", "warn") and not math.isnan(v.limit):
        side = f" (limit {_fmt(v.limit)}, {v.tier})"
    px = f", worst pixel {v.worst_pixel}" if v.worst_pixel else ""
    sh = f", {_fmt(v.share_over)} % px over" if not math.isnan(v.share_over) else ""
    if not v.metric:  # a cell- or run-level verdict: its message is the whole story
        return f"{v.status.upper()} {v.rule}: {v.message}"
    return (f"{v.status.upper()} {v.rule}: {_metric_at(v)} = {_fmt(v.value)}{side}{sh}{px}"
            f"{'; ' + v.message if v.message else ''}")


def write_markdown(verdicts: list[Verdict], path, *, title: str = "rastray gate", max_rows: int = 200) -> str:
    """Markdown summary (worst cells first) written to ``path`` (None: only returned)."""
    counts = {s: sum(v.status == s for v in verdicts) for s in STATUSES}
    cells = by_cell(verdicts)
    cst = {s: sum(cell_status(vs) == s for _, vs in cells) for s in STATUSES}
    code = exit_code(verdicts)
    head = {0: "PASS", 1: "WARN", 2: "FAIL", 3: "UNUSABLE INPUT"}[code]
    lines = [f"## {title}: {head}", "",
             f"{len(cells)} cells: " + ", ".join(f"{cst[s]} {s}" for s in STATUSES if cst[s]) +
             f" | {len(verdicts)} checks: " + ", ".join(f"{counts[s]} {s}" for s in STATUSES if counts[s]), ""]
    for note in getattr(verdicts, "notes", []):
        lines += [f"> warning: {note}", ""]
    bad = [v for _, vs in cells for v in sorted(vs, key=lambda v: (-_RANK[v.status], -_excess(v)))
           if v.status in ("fail", "error", "warn")]
    if bad:
        lines += ["| status | cell | rule | metric @ region | value | limit | tier | share over % | worst pixel | note |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for v in bad[:max_rows]:
            note = v.message.replace("|", "\\|")
            lines.append(f"| **{v.status}** | `{v.cell_id}` | {v.rule} | {_metric_at(v)} | {_fmt(v.value)} | "
                         f"{_fmt(v.limit)} | {v.tier} | {_fmt(v.share_over)} | {v.worst_pixel} | {note} |")
        if len(bad) > max_rows:
            lines.append(f"\n... and {len(bad) - max_rows} more (see gates.parquet)")
        lines.append("")
    lines += ["<details><summary>every cell</summary>", "",
              "| cell | scene | impl | settings | status | checks | worst check |", "|---|---|---|---|---|---|---|"]
    for cid, vs in cells:
        ran = [v for v in vs if v.status != "skipped"] or vs
        w = max(ran, key=lambda v: (_RANK[v.status], _excess(v),
                                    -abs(v.value - v.limit) / (abs(v.limit) + 1e-12)
                                    if not (math.isnan(v.value) or math.isnan(v.limit)) else -math.inf))
        lines.append(f"| `{cid}` | {w.scene} | {w.impl} | {w.settings_label} | {cell_status(vs)} | {len(vs)} | "
                     f"{w.rule} = {_fmt(w.value)} (limit {_fmt(w.limit)}) |")
    lines += ["", "</details>", ""]
    text = "\n".join(lines)
    if path is not None:
        _atomic_write(Path(path), text)
    return text


def write_junit(verdicts: list[Verdict], path, *, suite: str = "rastray-gate") -> str:
    """JUnit XML: one testcase per cell (classname = suite.scene, name = impl[settings]); failing
    and erroring checks become <failure>/<error> with their numbers, warnings go to system-out."""
    import xml.etree.ElementTree as ET

    cells = by_cell(verdicts)
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(cells)))
    nf = ne = ns = 0
    for cid, vs in cells:
        v0 = vs[0]
        tc = ET.SubElement(ts, "testcase", classname=f"{suite}.{v0.scene}",
                           name=f"{v0.impl}[{v0.settings_label}]", time="0")
        st = cell_status(vs)
        fails = [v for v in vs if v.status == "fail"]
        errs = [v for v in vs if v.status == "error"]
        if errs:
            ne += 1
            el = ET.SubElement(tc, "error", message="; ".join(f"{v.rule}: {v.message}" for v in errs)[:500])
            el.text = "\n".join(verdict_line(v) for v in errs + fails)
        elif fails:
            nf += 1
            el = ET.SubElement(tc, "failure", message="; ".join(
                f"{v.rule} {_metric_at(v)}={_fmt(v.value)} limit {_fmt(v.limit)}" for v in fails)[:500])
            el.text = "\n".join(verdict_line(v) for v in fails)
        elif st == "skipped":
            ns += 1
            ET.SubElement(tc, "skipped", message="; ".join(v.message for v in vs)[:500])
        out = ET.SubElement(tc, "system-out")
        out.text = f"cell {cid}\n" + "\n".join(verdict_line(v) for v in vs)
    ts.set("failures", str(nf))
    ts.set("errors", str(ne))
    ts.set("skipped", str(ns))
    text = ET.tostring(root, encoding="unicode")
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + text + "\n"
    if path is not None:
        _atomic_write(Path(path), text)
    return text


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def append_verdicts(run_dir, verdicts: list[Verdict], *, thresholds: Thresholds | None = None,
                    baseline=None) -> Path:
    """Append the verdict rows to RUN_DIR/gates.parquet (read, concatenate, atomic rewrite)."""
    import pandas as pd

    path = Path(run_dir) / "gates.parquet"
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    new = pd.DataFrame([{**v.row(), "gated_at": stamp,
                         "thresholds": thresholds.path if thresholds else "",
                         "thresholds_sha": thresholds.sha if thresholds else "",
                         "baseline": str(baseline) if baseline else ""} for v in verdicts])
    if path.exists():
        new = pd.concat([pd.read_parquet(path), new], ignore_index=True)
    tmp = path.with_name(f".gates.{os.getpid()}.tmp.parquet")
    new.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


def update_baseline(run_dir, baseline_dir, verdicts: list[Verdict]) -> dict:
    """Rewrite in ``baseline_dir`` only the entries of cells that failed or are new (not in the
    baseline): their cells/ record, frames and references, then its results table. A missing
    baseline directory becomes a copy of the run. Returns {'updated': [...], 'added': [...]}."""
    import shutil

    import pandas as pd

    run, bdir = Path(run_dir), Path(baseline_dir)
    cur = pd.read_parquet(run / "results.parquet")
    if not (bdir / "results.parquet").exists():
        shutil.copytree(run, bdir, dirs_exist_ok=True, ignore=shutil.ignore_patterns("gates.parquet", "report"))
        return {"updated": [], "added": sorted(cur["cell_id"].astype(str))}
    base = pd.read_parquet(bdir / "results.parquet")
    known = set(base["cell_id"].astype(str))
    failing = {v.cell_id for v in verdicts if v.status in ("fail", "error")}
    added = sorted(set(cur["cell_id"].astype(str)) - known)
    updated = sorted(failing & known)
    todo = set(added) | set(updated)
    if not todo:
        return {"updated": [], "added": []}
    rows = cur[cur["cell_id"].astype(str).isin(todo)]
    for _, r in rows.iterrows():
        cid = str(r["cell_id"])
        for sub, pattern in (("cells", f"{cid}.json"), ("frames", f"{cid}.*")):
            for src in (run / sub).glob(pattern):
                (bdir / sub).mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, bdir / sub / src.name)
        for col in ("ref_path",):
            rel = r.get(col)
            if isinstance(rel, str) and rel and (run / rel).exists() and not (bdir / rel).exists():
                (bdir / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(run / rel, bdir / rel)
    merged = pd.concat([base[~base["cell_id"].astype(str).isin(todo)], rows], ignore_index=True)
    merged = merged.sort_values([c for c in ("scene", "impl", "settings_label") if c in merged.columns],
                                kind="stable").reset_index(drop=True)
    for name, writer in (("results.parquet", lambda p: merged.to_parquet(p, index=False)),
                         ("results.csv", lambda p: merged.to_csv(p, index=False))):
        tmp = bdir / f".{name}.{os.getpid()}.tmp"
        writer(tmp)
        os.replace(tmp, bdir / name)
    return {"updated": updated, "added": added}


