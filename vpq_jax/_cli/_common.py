"""What the ``vpq`` commands share: argument types and options, mesh loading, signal
holding, the output directory (checked first, written all at once), JSON records, progress
over stages, the soft model's build line and the end of a job.

Every command module (``_measure``, ``_sphere``, ``_verify``, ``_best_view``, ``_select``,
``_demo``, ``_path``, ``_smooth``, ``_batch``) imports from here, and `_main` (the parser
and `main`) imports the command modules: data flows one way, ``_common`` <- commands <-
``_main``. Heavy imports (jax, numpy, the vpq_jax internals) happen inside the functions,
so that ``vpq --help`` is fast. Commands call `load` through this module (``_common.load``)
so that tests can replace it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from .._errors import AUTO
from .._json import dumps

DEMO_PREFIX = "demo:"
MESH_HELP = "mesh file, or demo:mug / demo:blocks / demo:town"
DISTANCE_HELP = "eye distance / radius"


# -- arguments ---------------------------------------------------------------------------


def add_command(sub: Any, name: str, *, mesh: bool = True, **parser: Any):
    """The parser of the command ``name`` (``parser``: its help, description...), with its
    MESH argument unless ``mesh=False``."""
    p = sub.add_parser(name, **parser)
    if mesh:
        p.add_argument("mesh", metavar="MESH", help=MESH_HELP)
    return p


def add_distance(p: Any, default: float | None = 3.0, help: str = DISTANCE_HELP) -> None:
    """``--distance`` (eye distance in bounding radii), with its old spelling
    ``--distance-factor`` accepted and not shown."""
    p.add_argument("--distance", type=float, default=default, help=help)
    p.add_argument(
        "--distance-factor",
        dest="distance",
        type=float,
        default=argparse.SUPPRESS,
        help=argparse.SUPPRESS,
    )


def add_outputs(p: Any, out: str) -> None:
    """``--resolution``, ``--out``, ``--json`` and ``--quiet`` of the search and path
    commands."""
    add_resolution(p)
    p.add_argument("--out", default=out, metavar="DIR", help=f"output directory (default {out})")
    p.add_argument("--json", action="store_true", help="print the JSON record to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output")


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


def add_resolution(p: Any) -> None:
    """The ``--resolution`` option of every command that reports exact values."""
    p.add_argument(
        "--resolution",
        type=resolution_arg,
        default=AUTO,
        metavar="auto|N",
        help="exact values: auto (converged visible solid angles, the heuristic and "
        "pictures from a 512x512 image; the default) or an item buffer of N x N pixels",
    )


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


def load(spec: str):
    """A `vpq_jax.Mesh` from a path or ``demo:<kind>``."""
    import vpq_jax

    from .._geometry._demo import demo_mesh

    if spec.startswith(DEMO_PREFIX):
        return vpq_jax.load_mesh(demo_mesh(spec[len(DEMO_PREFIX) :]), name=spec)
    return vpq_jax.load_mesh(spec)


# -- report text -------------------------------------------------------------------------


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


def json_lines(record: dict[str, Any]) -> str:
    """JSON with one top-level key per line and each value compact (non-finite numbers as
    null, no -0.0)."""
    rows = (f" {json.dumps(k)}: {dumps(v)}" for k, v in record.items())
    return "{\n" + ",\n".join(rows) + "\n}\n"


def check_some_view_sees(visible_faces: Any) -> None:
    """`EmptyViewError` if no view of a sweep (``visible_faces`` per view) sees the mesh."""
    import vpq_jax

    if not (visible_faces > 0).any():
        raise vpq_jax.EmptyViewError(
            f"none of the {len(visible_faces)} views sees the mesh (a flat mesh seen edge-on "
            "from every view?); use more --views"
        )


# -- signals -----------------------------------------------------------------------------


class Signals:
    """Signal handling while `main` runs (in the main thread): SIGTERM raises
    KeyboardInterrupt as SIGINT does, so that every clean-up written for Ctrl-C runs (a
    second SIGTERM is ignored, so that the clean-up is not cut short); inside `held` both
    signals wait for the end of the block, so that output files move into place together."""

    current: Signals | None = None  # the one installed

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
def signals() -> Iterator[Signals]:
    """Install a `Signals` for SIGINT and SIGTERM in the block, and put the previous
    handlers back after it. A signal the process was started ignoring (``nohup``, a
    background job) stays ignored. Only the main thread can take signals: elsewhere the
    handlers stay as they are."""
    import signal
    import threading

    state = Signals()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = {
        s: signal.signal(s, state.handle)
        for s in (signal.SIGINT, signal.SIGTERM)
        if signal.getsignal(s) is not signal.SIG_IGN
    }
    Signals.current = state
    try:
        yield state
    finally:
        Signals.current = None
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Ctrl-C and SIGTERM take effect at the end of the block, not inside it."""
    state = Signals.current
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


# -- the output directory ----------------------------------------------------------------


def check_out(out: str) -> None:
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
        with held():  # the probe is removed, whatever arrives
            for folder in reversed(missing):
                os.mkdir(folder)
            os.rmdir(tempfile.mkdtemp(prefix=".vpq-tmp-", dir=out))
    except OSError as exc:
        raise PermissionError(f"{cannot}: {exc.strerror or type(exc).__name__}") from None
    finally:
        for folder in missing:
            with contextlib.suppress(OSError):
                os.rmdir(folder)


@contextlib.contextmanager
def staged(out: str) -> Iterator[str]:
    """A temporary directory inside ``out``; its files are moved into ``out`` on success,
    and it is removed either way (so a failure adds no files to ``out``)."""
    import shutil
    import tempfile

    created = not os.path.exists(out)
    tmp = None
    try:
        with held():  # the folders exist together, or not at all
            os.makedirs(out, exist_ok=True)
            tmp = tempfile.mkdtemp(prefix=".vpq-tmp-", dir=out)
        yield tmp
        with held():  # all the files appear, or (before the block) none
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


def write_json(tmp: str, name: str, record: dict[str, Any]) -> None:
    """``record`` as `json_lines` into the file ``name`` of ``tmp``."""
    with open(os.path.join(tmp, name), "w") as fh:
        fh.write(json_lines(record))


def print_written(out: str, names: Sequence[str]) -> None:
    """One ``wrote <out>/<name>`` line per file."""
    for f in names:
        print(f"wrote {os.path.join(out, f)}")


# -- the soft-model jobs (best-view, select, demo, path, smooth) -------------------------


class Stages:
    """Progress over named stages on stderr: a bar of stages done with the current stage
    in its label (``--quiet`` turns it off)."""

    def __init__(self, label: str, stages: list[str], enabled: bool):
        from .._progress import Progress

        self.label, self.stages, self.enabled = label, stages, enabled
        self.bar = Progress(len(stages), label, enabled=enabled)
        self.done = -1

    def __call__(self, stage: str) -> None:
        self.done += 1
        self.bar.label = f"{self.label}: {stage}"
        self.bar(min(self.done, len(self.stages) - 1), len(self.stages))

    def close(self) -> None:
        self.bar(len(self.stages), len(self.stages))
        self.bar.close()


def announce_model(mesh: Any, quiet: bool) -> None:
    """Raise now what building the default soft model (`build_model`) would raise, then
    say on stderr, unless ``quiet``, that it is built."""
    from .._search._best_view import check_model

    check_model(mesh)  # what the build would refuse, before saying that it builds
    if not quiet:
        print(f"{mesh.name}: building the soft model ({mesh.num_faces} faces)", file=sys.stderr)


def soft_model(mesh: Any, distance: float, quiet: bool):
    """The soft model the searches build by default (`build_model`), its masks sampled at
    ``distance`` radii; says so on stderr unless ``quiet``."""
    from .._search._best_view import build_model

    announce_model(mesh, quiet)
    return build_model(mesh, distance)


def finish(args: argparse.Namespace, document: Any, names: Sequence[str], t0: float) -> None:
    """The end of a job: the JSON document alone on stdout with ``--json``, else the files
    written; the time taken on stderr unless ``--quiet``."""
    if args.json:  # stdout is the JSON document alone
        print(dumps(document))
    else:
        print_written(args.out, names)
    if not args.quiet:
        print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)


@dataclass(frozen=True)
class Search:
    """One search of `search_job`: ``check(args)`` before any work, then
    ``run(mesh, args, model, tmp, shared) -> record`` (its files written into ``tmp``, its
    lines printed unless ``--json``; ``model``: the shared soft model, or None for the
    search to build its own; ``shared``: the seconds of the shared stages, load and build,
    for its record's timings); ``key`` names its record when a job has several."""

    key: str
    check: Callable[[argparse.Namespace], None]
    run: Callable[[Any, argparse.Namespace, Any, str], dict[str, Any]]
    files: tuple[str, ...] | Callable[[argparse.Namespace], tuple[str, ...]]


def parse_region(text: str, name: str = "--region") -> tuple[list[float], list[float]]:
    """``"xmin,ymin,zmin,xmax,ymax,zmax"`` -> (lo, hi); `ValueError` naming ``name``."""
    try:
        v = [float(p) for p in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not all(abs(x) < float("inf") for x in v):
        raise ValueError(f"{name} must be six finite numbers xmin,ymin,zmin,xmax,ymax,zmax, "
                         f"got {text!r}")  # fmt: skip
    return v[:3], v[3:]


def add_clearance(p: Any, what: str) -> None:
    p.add_argument(
        "--clearance", type=float, default=None,
        help=f"{what}: least distance from an eye to any surface, in the mesh's units "
        "(default: 0.5 %% of the bounding radius)",
    )  # fmt: skip


def search_job(args: argparse.Namespace, searches: Sequence[Search]) -> int:
    """``vpq best-view``, ``vpq select`` and ``vpq demo``: check everything, load the mesh,
    build one soft model for every search, run them into one output directory."""
    from .._errors import check_resolution
    from .._search._best_view import distance_bounds

    check_out(args.out)
    check_resolution("--resolution", args.resolution, 8)
    distance_bounds(args.distance)
    for search in searches:
        search.check(args)
    t_load = time.perf_counter()
    mesh = load(args.mesh)
    t0 = time.perf_counter()
    shared = {"load": t0 - t_load}
    if len(searches) > 1:  # one model for all
        model = soft_model(mesh, args.distance, args.quiet)
        shared["build"] = time.perf_counter() - t0
    else:  # the search builds its own, and `best_view` frees it before its exact pass
        announce_model(mesh, args.quiet)
        model = None
    records = {}
    with staged(args.out) as tmp:
        for search in searches:
            # the shared stages' times, in the record the search writes as result.json
            records[search.key] = search.run(mesh, args, model, tmp, shared)
    names = [f for s in searches for f in (s.files(args) if callable(s.files) else s.files)]
    finish(args, records if len(records) > 1 else next(iter(records.values())), names, t0)
    return 0
