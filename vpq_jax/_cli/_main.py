"""The ``vpq`` command line: ``vpq measure``, ``vpq sphere``, ``vpq verify`` here;
``vpq best-view``, ``vpq select`` and ``vpq demo`` in `_cli_views`; ``vpq batch`` in
`_cli_batch`.

Heavy imports (jax, trimesh, matplotlib, the vpq_jax internals) happen inside the command
functions so that ``vpq --help`` is fast. Bad input ends in one line ``vpq: error: ...`` on
stderr and exit code 2; outputs are written to a temporary directory inside the output
directory and moved into place only once everything has been computed and written.
Ctrl-C (SIGINT) and SIGTERM (``timeout``, ``kill``, a batch system) both stop a command the
same way, removing its temporary directory: exit code 130 after Ctrl-C, 143 after SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from typing import Any, NoReturn

from .._errors import AUTO, check_resolution
from .._json import dumps, no_negative_zero

DEMO_PREFIX = "demo:"
MEASURES = ("kl", "entropy", "entropy_background", "heuristic")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors, ``vpq: error: <message>``, exit code 2."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see '{self.prog} --help')")


class _UsageError(Exception):
    pass


EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C
EXIT_TERMINATED = 143  # 128 + SIGTERM


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vpq`` command with ``argv`` (``sys.argv[1:]`` by default); return the exit
    code: 0 on success, 2 on bad input, 130 after Ctrl-C, 143 after SIGTERM."""
    with _signals() as signals:
        try:
            return _main(argv)
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM, wherever it arrives
            code = _interrupted(signals.terminated)
    if argv is None:
        # The process ends here (the `vpq` script, `python -m vpq_jax._cli`), its clean-up
        # done. An interrupted jit call can leave XLA compiling in a thread of its own, and
        # the interpreter's teardown then destroys the JAX client under it (a segmentation
        # fault, seen 1 run in 8): end without the teardown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _main(argv: Sequence[str] | None) -> int:
    args_in = _join_eye(list(sys.argv[1:] if argv is None else argv))
    parser = _build_parser()
    try:
        args = parser.parse_args(args_in)
    except _UsageError as exc:
        return _fail(str(exc))
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else 0
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        for cat in (DeprecationWarning, PendingDeprecationWarning, FutureWarning):
            warnings.simplefilter("ignore", cat)
        warnings.showwarning = _show_warning
        try:
            # (``vpq batch`` computes in worker processes, which turn it on themselves)
            if os.environ.get("VPQ_COMPILATION_CACHE", "1") != "0" and args.uses_jax:
                from .._cache import enable_compilation_cache

                enable_compilation_cache()
            return int(args.func(args) or 0)
        except (ValueError, OSError) as exc:  # VPQError is a ValueError
            return _fail(str(exc) or type(exc).__name__)
        except MemoryError:  # what the estimates (`_memory`) did not foresee
            return _fail(
                "out of memory (MemoryError): try smaller settings, e.g. --resolution, "
                "--views or --samples"
            )


class _Signals:
    """Signal handling while `main` runs (in the main thread): SIGTERM raises
    KeyboardInterrupt as SIGINT does, so that every clean-up written for Ctrl-C runs (a
    second SIGTERM is ignored, so that the clean-up is not cut short); inside `_held` both
    signals wait for the end of the block, so that output files move into place together."""

    current: _Signals | None = None  # the one installed

    def __init__(self) -> None:
        self.terminated = False
        self.holding = False
        self.pending = False

    def handle(self, signum: int, frame: Any) -> None:
        import signal

        if signum == signal.SIGTERM:
            if self.terminated:
                return
            self.terminated = True
        if self.holding:
            self.pending = True
            return
        raise KeyboardInterrupt


@contextlib.contextmanager
def _signals() -> Iterator[_Signals]:
    """Install a `_Signals` for SIGINT and SIGTERM in the block, and put the previous
    handlers back after it. A signal the process was started ignoring (``nohup``, a
    background job) stays ignored. Only the main thread can take signals: elsewhere the
    handlers stay as they are."""
    import signal
    import threading

    state = _Signals()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = {
        s: signal.signal(s, state.handle)
        for s in (signal.SIGINT, signal.SIGTERM)
        if signal.getsignal(s) is not signal.SIG_IGN
    }
    _Signals.current = state
    try:
        yield state
    finally:
        _Signals.current = None
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def _held() -> Iterator[None]:
    """Ctrl-C and SIGTERM take effect at the end of the block, not inside it."""
    state = _Signals.current
    if state is None:
        yield
        return
    state.holding = True
    try:
        yield
    finally:
        state.holding = False
        if state.pending:
            state.pending = False
            raise KeyboardInterrupt


def _interrupted(terminated: bool) -> int:
    if terminated:
        print("vpq: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    print("vpq: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def _fail(message: str) -> int:
    lines = message.strip().splitlines() or ["failed"]
    print(f"vpq: error: {lines[0]}", file=sys.stderr)
    return 2


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    text = (str(message).strip().splitlines() or [category.__name__])[0]
    print(f"vpq: warning: {text}", file=sys.stderr)


def _join_eye(argv: list[str]) -> list[str]:
    """``--eye -1,0,0`` -> ``--eye=-1,0,0`` (argparse would take ``-1,0,0`` for an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] == "--eye" and i + 1 < len(argv):
            out.append(f"--eye={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="vpq",
        description="Viewpoint quality of 3D meshes (entropy, KL, heuristic), on JAX.",
        epilog="MESH is a mesh file (any format trimesh reads) or demo:mug / demo:blocks.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("measure", help="measures of one view", description="Measures of one view.")
    p.add_argument("mesh", metavar="MESH", help="mesh file, or demo:mug / demo:blocks")
    p.add_argument("--eye", required=True, help="camera position x,y,z (e.g. --eye=-3,1,2)")
    add_resolution(p)
    p.add_argument("--fov", type=float, default=None, help="full fov in degrees (default: fit)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_measure)

    p = sub.add_parser(
        "sphere",
        help="every view of a viewpoint sphere: picture, best/worst renders, JSON",
        description="Exact measures at every sample of a viewpoint sphere.",
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file, or demo:mug / demo:blocks")
    _sphere_options(p, views=642, out="vpq-out")
    p.add_argument("--kind", choices=("fibonacci", "icosphere"), default="fibonacci")
    p.add_argument("--measure", choices=MEASURES, default="kl", help="default kl")
    p.add_argument("--distance-factor", type=float, default=3.0, help="eye distance / radius")
    p.set_defaults(func=_cmd_sphere)

    p = sub.add_parser(
        "verify",
        help="soft model vs exact pass over a viewpoint sphere: table, picture, JSON",
        description="Compare the soft (differentiable) model with the exact pass: per-view "
        "relative errors, Spearman rank correlation and the regret of the soft best view.",
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file, or demo:mug / demo:blocks")
    p.add_argument("--views", type=int, default=642, help="viewpoints compared (default 642)")
    add_resolution(p)
    p.add_argument(
        "--samples",
        type=int,
        default=None,
        help="soft model sample views (default: SoftModel.build's)",
    )
    p.add_argument("--kind", choices=("fibonacci", "icosphere"), default="fibonacci")
    p.add_argument("--measure", choices=MEASURES, default="kl", help="pictured (default kl)")
    p.add_argument("--distance-factor", type=float, default=3.0, help="eye distance / radius")
    p.add_argument("--out", default="vpq-verify", metavar="DIR", help="default vpq-verify")
    p.add_argument("--json", action="store_true", help="print the JSON record to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_verify)
    from . import _batch as _cli_batch, _path as _cli_path, _views as _cli_views

    mesh_help = "mesh file, or demo:mug / demo:blocks"
    _cli_views.add_commands(sub, mesh_help)
    _cli_path.add_commands(sub, mesh_help)
    _cli_batch.add_commands(sub)
    parser.set_defaults(uses_jax=True)
    return parser


def _sphere_options(p: argparse.ArgumentParser, *, views: int, out: str):
    p.add_argument("--views", type=int, default=views, help=f"sample count (default {views})")
    add_resolution(p)
    p.add_argument("--out", default=out, metavar="DIR", help=f"output directory (default {out})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolution_arg(text: str) -> int | str:
    """argparse type of ``--resolution``: ``"auto"`` or a whole number of pixels (its range
    is checked by the command: `check_resolution`)."""
    try:
        return int(text)
    except ValueError:
        pass
    if text.strip().lower() == AUTO:
        return AUTO
    raise argparse.ArgumentTypeError(f"must be 'auto' or a number of pixels, got {text!r}")


def add_resolution(p: argparse.ArgumentParser) -> None:
    """The ``--resolution`` option of every command that reports exact values."""
    p.add_argument(
        "--resolution",
        type=resolution_arg,
        default=AUTO,
        metavar="auto|N",
        help="exact values: auto (converged visible solid angles, the heuristic and "
        "pictures from a 512x512 image; the default) or an item buffer of N x N pixels",
    )


def resolution_text(resolution: int | str, side: int) -> str:
    """How the exact values were found, for a report line: ``"converged (512x512 image)"``
    or ``"256x256 pixels"``."""
    if resolution == AUTO:
        return f"converged ({side}x{side} image)"
    return f"{side}x{side} pixels"


def image_side(resolution: int | str) -> int:
    """The item buffer's side at ``resolution``: the image of ``"auto"``
    (`vpq_jax._exact._view.IMAGE_RESOLUTION`) or the number itself. Pictures are renders of it,
    so that drawing a view never computes converged values."""
    from .._exact._view import parse_resolution

    return parse_resolution(resolution)[0]


def with_error(value: float, error: float | None = None) -> str:
    """``"1.23457 ± 0.00031"``: a value to 6 significant digits and its error estimate to
    2 (no ``±`` without an estimate, NaN for VMI's, or for a value that is not finite: an
    empty view's KL)."""
    text = f"{value + 0.0:.6g}"
    if error is None or not (abs(value) < float("inf") and abs(error) < float("inf")):
        return text
    return f"{text} ± {error + 0.0:.2g}"


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vpq_jax")
    except PackageNotFoundError:
        return "0.0.0"


def load(spec: str):
    """A `vpq_jax.Mesh` from a path or ``demo:<kind>``."""
    import vpq_jax

    from .._geometry._demo import demo_mesh

    if spec.startswith(DEMO_PREFIX):
        return vpq_jax.load_mesh(demo_mesh(spec[len(DEMO_PREFIX) :]), name=spec)
    return vpq_jax.load_mesh(spec)


def parse_vector(text: str, name: str = "--eye") -> list[float]:
    """``"x,y,z"`` -> three finite floats; `ValueError` naming ``name`` otherwise."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vec = [float(p) for p in parts]
    except ValueError:
        vec = []
    if len(vec) != 3 or not all(abs(v) < float("inf") for v in vec):
        raise ValueError(f"{name} must be three finite numbers x,y,z, got {text!r}")
    return vec


def _cmd_measure(args: argparse.Namespace) -> int:
    eye = parse_vector(args.eye)
    mesh = load(args.mesh)
    import numpy as np

    import vpq_jax

    view = vpq_jax.exact_view(mesh, np.array(eye), resolution=args.resolution, fov=args.fov)
    res = vpq_jax.view_measures(mesh, view)  # with "<measure>_error" estimates
    if args.json:
        extra = {
            "eye": eye,
            "fov": view.fov,
            "resolution": args.resolution,
            "image_resolution": view.resolution,  # pixel counts and the heuristic
            "converged": view.converged,
        }
        print(dumps({**res, **extra, "faces": mesh.num_faces, "mesh": mesh.name}))
        return 0
    print(
        f"{mesh.name}: {mesh.num_faces} faces, eye {eye}, fov {_fov_text(view.fov)} degrees, "
        f"{resolution_text(args.resolution, view.resolution)}"
    )
    res = no_negative_zero(res)
    for key in ("entropy", "entropy_background", "kl", "heuristic"):
        print(f"  {key:<20}{with_error(res[key], res.get(f'{key}_error'))}")
    print(f"  {'visible_faces':<20}{res['visible_faces']}")
    return 0


def _cmd_sphere(args: argparse.Namespace) -> int:
    _check_out(args.out)
    return _sphere_job(load(args.mesh), args)


def _check_out(out: str) -> None:
    """Fail now, before any work, unless ``out`` is a directory that files can be created
    in, or a path whose missing folders can be created. Checked by doing it (a probe folder
    made and removed, and any folder made for it removed again), not by permission bits
    alone: root passes every permission check, yet cannot write under a regular file, in
    /proc or on a read-only file system."""
    import tempfile

    if os.path.exists(out) and not os.path.isdir(out):
        raise NotADirectoryError(f"output path exists and is not a directory: {out}")
    path = os.path.abspath(out)
    missing = []  # folders to create, innermost first
    while not os.path.lexists(path):
        missing.append(path)
        path = os.path.dirname(path)
    cannot = f"cannot write to the output directory {out}"
    if not os.path.isdir(path):
        raise NotADirectoryError(f"{cannot}: {path} is not a directory")
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(f"{cannot}: {path} is not writable")
    try:
        with _held():  # the probe is removed, whatever arrives
            for folder in reversed(missing):
                os.mkdir(folder)
            os.rmdir(tempfile.mkdtemp(prefix=".vpq-tmp-", dir=out))
    except OSError as exc:
        raise PermissionError(f"{cannot}: {exc.strerror or type(exc).__name__}") from None
    finally:
        for folder in missing:
            with contextlib.suppress(OSError):
                os.rmdir(folder)


def _sphere_job(mesh: Any, args: argparse.Namespace) -> int:
    """Sweep, pick best/worst, render, then write sphere.png, best.png, worst.png and
    sphere.json into ``args.out``."""
    import vpq_jax

    from .._exact._render import save_image, shade
    from .._exact._sweep import best_index, worst_index
    from .._plot._sphere import plot_sphere
    from .._progress import Progress

    if args.views < 1:
        raise ValueError(f"--views must be a positive integer, got {args.views}")
    check_resolution("--resolution", args.resolution, 1)
    dirs = vpq_jax.sphere_points(args.views, args.kind)
    eyes = vpq_jax.viewpoints(mesh, dirs, args.distance_factor)
    bar = Progress(len(eyes), f"{mesh.name}: views", enabled=not args.quiet)
    try:
        sweep = vpq_jax.exact_sweep(mesh, eyes, resolution=args.resolution, progress=bar)
    finally:
        bar.close()
    values = sweep[args.measure] + 0.0  # + 0.0: no -0.0 in what is printed
    maximise = vpq_jax.MAXIMISE[args.measure]
    empty = sweep["visible_faces"] == 0  # empty-view values, ranked worst
    _check_some_view_sees(sweep["visible_faces"])
    best, worst = best_index(values, maximise, empty), worst_index(values, maximise, empty)
    views = {  # pictures: the item buffer (the image's under "auto")
        name: vpq_jax.exact_view(mesh, eyes[i], resolution=image_side(args.resolution))
        for name, i in (("best", best), ("worst", worst))
    }
    renders = {name: shade(mesh, view) for name, view in views.items()}
    record = {
        "mesh": mesh.name,
        "faces": mesh.num_faces,
        "degenerate_faces": int(mesh.degenerate.sum()),
        "center": mesh.center.tolist(),
        "radius": mesh.radius,
        "distance_factor": args.distance_factor,
        "distance": args.distance_factor * mesh.radius,
        "resolution": args.resolution,
        "image_resolution": views["best"].resolution,  # the heuristic's and the pictures'
        "fov": views["best"].fov,  # fitted to the bounding sphere, the same for every view
        "kind": args.kind,
        "views": len(eyes),
        "measure": args.measure,
        "maximise": maximise,
        "best_index": best,
        "worst_index": worst,
        "empty_views": int(empty.sum()),
        "directions": dirs.tolist(),
        "eyes": eyes.tolist(),
        "measures": {k: v.tolist() for k, v in sweep.items()},
    }
    label = args.measure
    title = f"{mesh.name}: {label} over {len(eyes)} viewpoints ({args.kind})"
    with _staged(args.out) as tmp:
        plot_sphere(
            dirs,
            values,
            label=label,
            path=os.path.join(tmp, "sphere.png"),
            maximise=maximise,
            title=title,
        )
        for name, rgb in renders.items():
            save_image(os.path.join(tmp, f"{name}.png"), rgb)
        with open(os.path.join(tmp, "sphere.json"), "w") as fh:
            fh.write(_json_lines(record))
    errors = sweep.get(f"{args.measure}_error")  # none for the heuristic
    for name, i in (("best", best), ("worst", worst)):
        d = ", ".join(f"{x:+.3f}" for x in dirs[i])
        value = with_error(values[i], None if errors is None else errors[i])
        print(f"{name:<5} {label} = {value} at view {i}, direction ({d})")
    for f in ("sphere.png", "best.png", "worst.png", "sphere.json"):
        print(f"wrote {os.path.join(args.out, f)}")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    """Soft vs exact; print the table, write verify.png and verify.json into ``args.out``."""
    _check_out(args.out)
    for opt in ("views", "resolution", "samples"):
        value = getattr(args, opt)
        if isinstance(value, int) and value < 1:  # (--resolution may be "auto")
            raise ValueError(f"--{opt} must be a positive integer, got {value}")
    mesh = load(args.mesh)
    import vpq_jax

    from .._plot._sphere import plot_verify

    options = {} if args.samples is None else {"samples": args.samples}
    vpq_jax.SoftModel.check(mesh, **options)  # what the build would refuse, before the line
    if not args.quiet:
        samples = "default" if args.samples is None else args.samples
        print(
            f"{mesh.name}: building and sweeping the soft model ({samples} sample views)",
            file=sys.stderr,
        )
    bar = _LazyProgress(f"{mesh.name}: exact views", enabled=not args.quiet)
    try:
        report = vpq_jax.verify(
            mesh,
            views=args.views,
            kind=args.kind,
            resolution=args.resolution,
            distance_factor=args.distance_factor,
            progress=bar,
            **options,
        )
    finally:
        bar.close()
    _check_some_view_sees(report.exact["visible_faces"])
    record = report.to_json()
    with _staged(args.out) as tmp:
        plot_verify(report, os.path.join(tmp, "verify.png"), measure=args.measure)
        with open(os.path.join(tmp, "verify.json"), "w") as fh:
            fh.write(_json_lines(record))
    if args.json:
        print(dumps(record))
        return 0
    t = report.timings
    exact = resolution_text(report.resolution, image_side(report.resolution))
    print(
        f"{report.mesh}: {report.faces} faces, {report.views} views ({report.kind}), exact "
        f"{exact}, soft model {report.samples} samples"
    )
    print(report.table())
    print(
        f"soft: build {t['build_s']:.2f} s, first sweep {t['soft_first_call_s']:.2f} s (jit), "
        f"sweep {t['soft_sweep_s']:.3f} s ({t['soft_ms_per_view']:.3g} ms/view); exact: "
        f"{t['exact_sweep_s']:.2f} s ({t['exact_ms_per_view']:.3g} ms/view); "
        f"speedup per view {t['speedup_per_view']:.0f}x"
    )
    for f in ("verify.png", "verify.json"):
        print(f"wrote {os.path.join(args.out, f)}")
    return 0


class _LazyProgress:
    """A `Progress` bar that starts its clock at the first call (``progress(0, total)``), so
    that the time spent before the exact sweep does not skew its ETA."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled, self.bar = label, enabled, None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from .._progress import Progress

            self.bar = Progress(total, self.label, enabled=self.enabled)
        self.bar(done, total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _check_some_view_sees(visible_faces: Any) -> None:
    """`EmptyViewError` if no view of a sweep (``visible_faces`` per view) sees the mesh."""
    import vpq_jax

    if not (visible_faces > 0).any():
        raise vpq_jax.EmptyViewError(
            f"none of the {len(visible_faces)} views sees the mesh (a flat mesh seen edge-on "
            "from every view?); use more --views"
        )


def _json_lines(record: dict[str, Any]) -> str:
    """JSON with one top-level key per line and each value compact (non-finite numbers as
    null, no -0.0)."""
    rows = (f" {json.dumps(k)}: {dumps(v)}" for k, v in record.items())
    return "{\n" + ",\n".join(rows) + "\n}\n"


def _fov_text(fov: float) -> str:
    """The fov in degrees to 4 significant digits, or more where 4 would round it up to the
    bound of the valid range, (0, 179) (178.96 is not "179")."""
    for digits in range(4, 18):
        text = f"{fov:.{digits}g}"
        if fov >= 179.0 or float(text) < 179.0:
            return text
    return repr(fov)


@contextlib.contextmanager
def _staged(out: str) -> Iterator[str]:
    """A temporary directory inside ``out``; its files are moved into ``out`` on success,
    and it is removed either way (so a failure adds no files to ``out``)."""
    import shutil
    import tempfile

    created = not os.path.exists(out)
    tmp = None
    try:
        with _held():  # the folders exist together, or not at all
            os.makedirs(out, exist_ok=True)
            tmp = tempfile.mkdtemp(prefix=".vpq-tmp-", dir=out)
        yield tmp
        with _held():  # all the files appear, or (before the block) none
            for name in sorted(os.listdir(tmp)):
                os.replace(os.path.join(tmp, name), os.path.join(out, name))
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                os.rmdir(out)
        raise
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
