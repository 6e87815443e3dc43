"""rastray: raytracing vs rasterization, measured.

Subcommands
  run        plan a suite, render references, time and compare every renderer, one row per cell
  scenes     list the suites and their scenes with the features each requires
  render     render one scene with one renderer to an image
  preview    draw a scene in 3D with pyvista (geometry, camera frustum, lights)
  doctor     show Python, Warp, Mitsuba, the Mitsuba variant and libLLVM chosen, EGL status, cores
  gate       check a run against thresholds (exit 0 pass, 1 warnings, 2 failure, 3 unusable input)
  report     write the HTML/Markdown speed/quality report of a run
  stability  run the numerical-stability sweeps into a run directory

Exit status (every command)
  0  success (gate: pass)         1  gate: warnings only
  2  bad input: a scene, suite or thresholds file, a flag, a --set or --param (gate: a failing check)
  3  unusable data: a corrupt or incomplete run directory, results table or frame
  4  an internal error of rastray (please report it with the --debug traceback)
Bad input is one line on stderr naming the file (or flag) and the field; --debug, anywhere on
the command line, shows the traceback as well.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from rastray.harness import env
from rastray.scenes.errors import EXIT_INPUT, InputError, RastrayError

EXIT_INTERNAL = 4


def _parse_sets(items, flag: str = "--set") -> dict:
    """--set key=value (value parsed as JSON when it can be: 4, 1e-4, true, "x")."""
    out = {}
    for it in items or []:
        if "=" not in it or not it.split("=", 1)[0].strip():
            raise InputError(f"{flag}: expected key=value, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except ValueError:
            out[k.strip()] = v
    return out


def _load_scene_arg(args):
    if getattr(args, "generator", None) and getattr(args, "scene", None):
        raise InputError("give --scene FILE or --generator NAME, not both")
    if getattr(args, "generator", None):
        from rastray.scenes.errors import SceneError
        from rastray.scenes.generators import make
        params = _parse_sets(getattr(args, "param", None), "--param")
        try:
            return make(args.generator, **params)
        except SceneError as exc:
            if exc.source:
                raise
            raise SceneError(exc.message, source=f"generator {args.generator}",
                             field=exc.field) from exc
        except (TypeError, ValueError, OverflowError) as exc:  # a parameter of the wrong type
            raise InputError(f"--param: generator {args.generator}: {type(exc).__name__}: "
                             f"{exc}") from exc
    if getattr(args, "param", None):
        raise InputError("--param is for --generator; a scene file has its own parameters")
    if not getattr(args, "scene", None):
        raise InputError("give --scene FILE or --generator NAME")
    from rastray.scenes.io import load_scene
    return load_scene(args.scene)


def _file_suite(paths: list[str]):
    """A suite made of scene files given on the command line (defaults for every renderer)."""
    from types import SimpleNamespace

    from rastray.scenes.io import load_scene

    items = []
    for p in paths:
        sc = load_scene(p)
        items.append(SimpleNamespace(scene=sc, generator=None, params={}, file=str(Path(p).resolve())))
    return SimpleNamespace(name="files", description="scene files from the command line", path="",
                           scenes=tuple(items), renderers={}, reference={}, timing={})


def _executor_options(args) -> dict:
    if args.executor != "dask":
        if args.scheduler or args.workers:
            raise ValueError("--scheduler and --workers need --executor dask")
        return {}
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {args.workers}")
    if args.scheduler and args.workers:
        raise ValueError("--workers starts a LocalCluster: give it or --scheduler, not both")
    return {"scheduler": args.scheduler, "workers": args.workers}


def cmd_run(args) -> int:
    from rastray.harness.plan import build_plan
    from rastray.harness.run import EXIT_USAGE, RunError, check_timeout, run_plan
    from rastray.scenes.errors import SceneError

    try:
        check_timeout(args.timeout)
        if args.suite:
            from rastray.scenes.suite import load_suite
            suite = load_suite(args.suite)
        else:
            suite = _file_suite(args.scene)
        plan = build_plan(suite, args.impl or None, source=getattr(suite, "path", ""))
        for k in ("repeats", "warmup"):
            if getattr(args, k) is not None:
                plan.timing[k] = getattr(args, k)
        print(f"rastray: suite {plan.suite_name}: {len(plan.scenes)} scenes, {len(plan.cells)} cells, "
              f"{len({r.ref_id for r in plan.refs})} references -> {args.out}", file=sys.stderr)
        s = run_plan(plan, args.out, resume=args.resume, retry_failed=args.retry_failed,
                     command=["rastray", *sys.argv[1:]], timeout_s=args.timeout,
                     progress=not args.no_progress, suite_path=getattr(suite, "path", ""),
                     executor=args.executor, executor_options=_executor_options(args), exr=args.exr)
    except (RunError, SceneError, ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"rastray run: {msg}", file=sys.stderr)
        return EXIT_USAGE
    print(f"rastray: {s.cells} rows in {s.run_dir}/results.parquet ({', '.join(f'{k}: {v}' for k, v in sorted(s.by_status.items()))}); "
          f"cells run {s.cells_run}; references rendered {s.refs_rendered}, cached {s.refs_cached}; {s.elapsed_s:.1f} s")
    if s.ref_errors:
        print(f"rastray run: {len(s.ref_errors)} reference(s) failed; their cells have no metrics "
              f"(--resume renders them and reruns those cells)", file=sys.stderr)
    if not s.by_status.get("ok"):
        print("rastray run: no cell was measured (every cell failed or could not run)", file=sys.stderr)
    return s.exit_status


def cmd_scenes(args) -> int:
    from rastray.scenes.suite import list_suites, load_suite

    names = [args.suite] if args.suite else list_suites()
    for n in names:
        try:
            s = load_suite(n)
        except FileNotFoundError as exc:
            raise InputError(f"--suite: {exc}") from exc
        print(f"suite {s.name}: {s.description}")
        for ss in s.scenes:
            sc = ss.scene
            print(f"  {sc.name:<32} {sc.camera.width}x{sc.camera.height:<5} tris={sc.num_triangles:<8} "
                  f"{','.join(sorted(sc.requires))}")
    return 0


def cmd_render(args) -> int:
    import time

    from rastray.harness import images
    from rastray.impls import base

    sc = _load_scene_arg(args)
    try:
        cls = base.get(args.impl)
    except KeyError as exc:
        raise InputError(f"--impl: {exc.args[0]}") from exc
    ok, why = cls.available()
    if not ok:
        raise InputError(f"--impl: {args.impl} unavailable: {why}")
    try:
        settings = cls.Settings.from_dict(_parse_sets(args.set), source="--set")
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith("--set") else f"--set: {msg}") from exc
    r = cls(settings)
    missing = r.supports(sc)
    if missing:
        raise InputError(f"--impl: {args.impl} cannot model {', '.join(missing)} "
                         f"({sc.source or sc.name})")
    t0 = time.perf_counter()
    stages = r.setup(sc)
    t1 = time.perf_counter()
    r.render()
    t2 = time.perf_counter()
    f = r.frame()
    r.close()
    out = Path(args.out)
    if f.rgb is not None:
        images.write_preview(out, f.rgb)
        images.write_exr(out.with_suffix(".exr"), f.rgb, f.depth)
    else:
        images.write_png(out, images.depth_preview(f.depth))
    print(f"{sc.name}: setup {t1 - t0:.3f} s {stages}, render {t2 - t1:.4f} s -> {out}")
    return 0


def cmd_preview(args) -> int:
    from rastray.reports.preview import preview_scene

    sc = _load_scene_arg(args)
    preview_scene(sc, args.out)
    print(f"{sc.name} -> {args.out}")
    return 0


def _dask_status(scheduler: str | None) -> dict:
    """Dask's version and, with a scheduler address, its workers (host, threads)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict = {}
    try:
        out["version"] = version("distributed")
    except PackageNotFoundError:
        out["version"] = None
        return out
    if scheduler:
        from rastray.scenes.errors import UnusableData

        try:
            from dask.distributed import Client

            with Client(scheduler, timeout=5) as c:
                info = c.scheduler_info().get("workers", {})
                out["workers"] = {a: {"host": w.get("host"), "nthreads": w.get("nthreads")}
                                  for a, w in info.items()}
        except (OSError, TimeoutError) as exc:
            raise UnusableData(f"--scheduler {scheduler}: cannot reach the Dask scheduler: {exc}") from None
    return out


def cmd_doctor(args) -> int:
    d = env.doctor()
    d["dask"] = _dask_status(getattr(args, "scheduler", None))
    if args.json:
        print(json.dumps(d, indent=2, default=str))
        return 0
    from rastray.impls import base

    print(f"python        {d['python']} ({d['executable']})")
    for k in ("rastray", "warp-lang", "mitsuba", "drjit", "pyvista", "vtk", "numpy", "pandas"):
        print(f"{k:<13} {d.get(k)}")
    print(f"variant       {d['mitsuba_variant']}")
    print(f"libLLVM       {d['llvm_path'] or '-'} (version {d['llvm_version'] or '-'})")
    print(f"  why         {d['variant_reason']}")
    print(f"  found       {', '.join(d['llvm_candidates']) or 'none'}")
    print(f"pyvista/EGL   {'ok' if d['pyvista_offscreen'] else 'UNAVAILABLE'}: {d['pyvista_detail']}")
    h = d["host"]
    print(f"host          {h['hostname']}: {h['cpu']}, {h['cores']} cores, {h['os']}")
    dk = d["dask"]
    print(f"dask          {dk.get('version') or 'not installed (--executor dask unavailable)'}")
    for a, w in (dk.get("workers") or {}).items():
        print(f"  worker      {a}: host {w['host']}, {w['nthreads']} thread(s)")
    if "workers" in dk and not dk["workers"]:
        print("  worker      none connected to the scheduler")
    for n in base.names():
        ok, why = base.get(n).available()
        print(f"renderer      {n:<20} {'available' if ok else 'unavailable: ' + why}")
    for n, why in base.broken().items():
        print(f"renderer      {n:<20} failed to load: {why}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rastray", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true",
                   help="show the traceback of an error (accepted anywhere on the command line)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    from rastray.harness.run import EXIT_HELP

    r = sub.add_parser("run", help="run a suite: references, timings, metrics, one row per cell",
                       epilog=EXIT_HELP)
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--suite", help="suite name (scenes/suites/NAME.toml) or path to a suite file")
    src.add_argument("--scene", action="append", metavar="FILE", help="a scene file (repeatable)")
    r.add_argument("--impl", action="append", metavar="NAME", help="renderer(s) to run (default: all)")
    r.add_argument("--out", required=True, metavar="DIR", help="run directory to write")
    r.add_argument("--resume", action="store_true",
                   help="continue a run: skip cells already stored; render missing or failed "
                        "references and rerun the cells that lacked them")
    r.add_argument("--retry-failed", action="store_true", help="with --resume: rerun error/timeout cells")
    r.add_argument("--timeout", metavar="S",
                   help="limit on a cell's own work in seconds, > 0 (worker start-up not counted; "
                        "references get 4x; suite default)")
    r.add_argument("--repeats", type=int, help="timed renders per cell (suite default)")
    r.add_argument("--warmup", type=int, help="untimed renders before timing (suite default)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--exr", action="store_true",
                   help="also write each frame as frames/CELL.exr (linear rgb + Z for image viewers; "
                        "the run itself needs only the npz and png)")
    r.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where cells run: local worker processes (default) or Dask distributed")
    r.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --executor dask: an existing scheduler (tcp://host:8786); without it "
                        "rastray starts a LocalCluster")
    r.add_argument("--workers", type=int, metavar="N",
                   help="with --executor dask and no --scheduler: LocalCluster worker processes "
                        "(one thread each; default: the number of cores)")
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("scenes", help="list suites and scenes with their features")
    s.add_argument("--suite", help="only this suite")
    s.set_defaults(func=cmd_scenes)

    for name, fn, hlp in (("render", cmd_render, "render one scene with one renderer"),
                          ("preview", cmd_preview, "pyvista view of a scene: geometry, frustum, lights")):
        q = sub.add_parser(name, help=hlp)
        q.add_argument("--scene", metavar="FILE", help="scene file (TOML/JSON)")
        q.add_argument("--generator", metavar="NAME", help="or a generator name")
        q.add_argument("--param", action="append", metavar="K=V", help="generator parameter (repeatable)")
        if name == "render":
            q.add_argument("--impl", required=True, help="renderer name")
            q.add_argument("--set", action="append", metavar="K=V", help="renderer setting (repeatable)")
        q.add_argument("--out", required=True, help="output PNG")
        q.set_defaults(func=fn)

    d = sub.add_parser("doctor", help="what runs here and why")
    d.add_argument("--json", action="store_true")
    d.add_argument("--scheduler", metavar="ADDRESS", help="also list the workers of this Dask scheduler")
    d.set_defaults(func=cmd_doctor)

    for cmd, mod in (("gate", "rastray.harness.gates"), ("report", "rastray.reports.cli"),
                     ("stability", "rastray.harness.stability")):
        try:
            module = __import__(mod, fromlist=["add_cli"])
            module.add_cli(sub)
        except (ImportError, AttributeError) as exc:
            q = sub.add_parser(cmd, help=f"(unavailable: {exc})")
            q.set_defaults(func=lambda a, e=exc: (print(f"rastray: unavailable: {e}", file=sys.stderr), 3)[1])
    return p


def error_line(exc: BaseException) -> tuple[int, str]:
    """(exit status, one-line message) of an exception raised by a command.

    The taxonomy (rastray.scenes.errors) decides: InputError (SceneError included) is 2,
    UnusableData 3. A few standard errors are input by nature (a file named on the command line
    that does not exist, a file that cannot be read). Anything else is an internal error (4).
    """
    if isinstance(exc, RastrayError):
        return exc.exit_code, str(exc)
    if isinstance(exc, (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError,
                        FileExistsError)):
        return EXIT_INPUT, f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)
    if isinstance(exc, MemoryError):
        return EXIT_INPUT, "out of memory (choose a smaller image or scene)"
    text = " ".join(str(exc).split()) or "no message"
    return EXIT_INTERNAL, f"internal error: {type(exc).__name__}: {text} (rerun with --debug for the traceback)"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("RASTRAY_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    env.prepare(quiet=True)
    os.environ.setdefault("WARP_QUIET", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"rastray {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        code, line = error_line(exc)
        if debug:
            import traceback

            traceback.print_exc()
        # one line: the message may hold newlines (a nested error), the user reads the first
        print(f"rastray {args.command}: {' '.join(line.split())}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
