"""The work of a batch for one mesh: `BatchOptions` (the settings that affect results) and
`run_one` (load, best view, optional view selection and picture, timed) -> one row.

This module imports neither jax nor numba at import time, so that a driver process and a
Dask worker can unpickle `BatchOptions` and `run_one` before their threads are pinned.
(`run_one` lives here rather than in `_batch` so that `_batch`, the driver, stays small.)
"""

from __future__ import annotations

import builtins
import dataclasses
import datetime
import hashlib
import json
import math
import os
import socket
import time
import traceback
import warnings
from typing import Any

from .._errors import VPQError, check_int, check_resolution
from .._measures import _registry
from ._store import ResultsError, empty_row

# The measures a batch can search (`best_view`'s), from the registry, which imports no jax:
# checking options stays free of it (tests/test_batch.py checks they are best_view's).
MEASURES = _registry.SEARCH_MEASURES


class BatchError(VPQError):
    """A batch cannot start: bad options, or a backend that is not available."""


class PictureError(ResultsError):
    """The picture of a mesh cannot be written: a problem of the batch's outputs, which
    ends the batch (`output_problem`), not a fact about the mesh to keep in its row."""


def output_problem(row: dict[str, Any], image_dir: str | None = None) -> str | None:
    """The message of an error row that records an output problem rather than one of its
    mesh: a `PictureError`, or, given ``image_dir``, an OS error naming it (the rows of
    versions that checked the pictures' folder only after the work: ``FileExistsError:
    [Errno 17] File exists: '<image_dir>'``); None otherwise."""
    error = row.get("error") or ""
    if row.get("status") != "error":
        return None
    kind, _, message = error.partition(": ")
    if kind == PictureError.__name__:
        return message
    builtin = getattr(builtins, kind, None)
    os_error = isinstance(builtin, type) and issubclass(builtin, OSError)
    return error if os_error and image_dir is not None and image_dir in message else None


@dataclasses.dataclass(frozen=True)
class BatchOptions:
    """The settings of a batch that change its results; their canonical JSON (`key`) is
    stored in each row, and a row is reused on resume only if it matches.

    Attributes:
        measure: what `best_view` optimises ("kl", "entropy", "entropy_background",
            "heuristic" or "vmi").
        select: also select this many views (`select_views`, mixture KL); None: no.
        images: write a PNG of the best view.
        starts, coarse, max_steps: `best_view`'s multi-start count, coarse sweep size and
            solver step limit.
        resolution: the exact pass's: "auto" (converged values; the heuristic and the PNG
            from a 512x512 image) or an item buffer of that many pixels a side (and the
            PNG's).
        samples: sample views of the soft model (None: `_best_view.build_model`'s).
        candidates: candidate views of `select_views`.
        distance_factor: eye distance in bounding radii (`batch`'s ``distance``; the
            field keeps its old name, which is part of the stored resume key).
        x64: compute with ``jax_enable_x64`` on (the model stays float32 either way);
            every row is computed in this mode whatever the worker process's default.
    """

    measure: str = "kl"
    select: int | None = None
    images: bool = False
    starts: int = 16
    coarse: int = 642
    max_steps: int = 100
    resolution: int | str = "auto"
    samples: int | None = None
    candidates: int = 2562
    distance_factor: float = 3.0
    x64: bool = False

    def __post_init__(self) -> None:
        if self.measure not in MEASURES:
            raise BatchError(f"unknown measure {self.measure!r}: use one of {', '.join(MEASURES)}")
        for name, low in (("starts", 1), ("coarse", 1), ("max_steps", 1)):
            check_int(name, getattr(self, name), low)
        # canonical ("auto" in any case is "auto"), as the resume key compares it
        object.__setattr__(self, "resolution", check_resolution("resolution", self.resolution, 8))
        check_int("candidates", self.candidates, 2)
        if self.select is not None:
            from .._search._select import MAX_N

            check_int("select", self.select, 1)
            # select_views's bounds, refused up front rather than as an error row per mesh
            if self.select > min(MAX_N, self.candidates):
                bound = f"the {self.candidates} candidates"
                if self.candidates >= MAX_N:
                    bound = f"{MAX_N}, the most select_views takes by default"
                raise BatchError(f"select = {self.select} views is more than {bound}")
        if self.samples is not None:
            check_int("samples", self.samples, 7)  # SoftModel.build needs more than k = 6
        if self.starts > self.coarse:
            raise BatchError(
                f"starts ({self.starts}) cannot exceed the coarse sweep's {self.coarse} views"
            )
        d = self.distance_factor
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 1:
            raise BatchError(f"distance_factor must be a number > 1 (bounding radii), got {d!r}")
        for name in ("images", "x64"):
            if not isinstance(getattr(self, name), bool):
                raise BatchError(f"{name} must be True or False, got {getattr(self, name)!r}")

    def key(self) -> str:
        """Canonical JSON of the options (sorted keys): the resume key's options part."""
        values = dataclasses.asdict(self)
        values["distance_factor"] = float(values["distance_factor"])
        return json.dumps(values, sort_keys=True, separators=(",", ":"))


def file_sha256(path: str) -> str:
    """Hex SHA-256 of the bytes of ``path``."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def image_path(image_dir: str, path: str, sha256: str, key: str) -> str:
    """Where the PNG of ``path``'s best view goes: named after the file, with a tag of its
    path, content and options so that different meshes and runs never share a picture."""
    stem = os.path.splitext(os.path.basename(path))[0]
    tag = hashlib.sha256(f"{path}\0{sha256}\0{key}".encode()).hexdigest()[:12]
    return os.path.join(image_dir, f"{stem}-{tag}.png")


def error_row(path: str, options: BatchOptions, error: str, worker: str | None = None) -> dict:
    """A row with status "error" and ``error`` for ``path``, nothing computed (a worker
    that died, a failed task). The content hash is filled in if the file can be read, so
    that a resumed batch keeps the row like any other error row."""
    row = _base_row(path, options, worker)
    row.update(status="error", error=error)
    try:
        row["sha256"] = file_sha256(path)
    except OSError:
        pass
    return row


def _base_row(path: str, options: BatchOptions, worker: str | None) -> dict[str, Any]:
    from .. import __version__

    row = empty_row()
    row.update(
        path=path,
        name=os.path.basename(path),
        measure=options.measure,
        options=options.key(),
        version=__version__,
        worker=worker or f"{socket.gethostname()}:{os.getpid()}",
        worker_cpus=sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    )
    return row


def describe_error(exc: BaseException) -> str:
    """``"<Type>: <message>"``; for errors other than vpq_jax's and OS errors, also where
    they were raised (file:line in function), which a one-line message would hide."""
    text = f"{type(exc).__name__}: {str(exc).strip() or '(no message)'}"
    if not isinstance(exc, (VPQError, OSError)):
        frames = traceback.extract_tb(exc.__traceback__)
        if frames:
            f = frames[-1]
            text += f" (at {os.path.basename(f.filename)}:{f.lineno} in {f.name})"
    return text


def run_one(
    path: str, options: BatchOptions, image_dir: str | None = None, worker: str | None = None
) -> dict[str, Any]:
    """Best view (and optionally view selection and a PNG) of the mesh file ``path``, as one
    results row (`vpq_jax._batch._store.COLUMNS`). Never raises for a bad mesh or a failed
    computation: those give status "error" with the exception in ``error``. Python warnings
    raised meanwhile go into ``warnings``.

    ``image_dir``: folder of the PNGs (needed when ``options.images``); ``worker``: a label
    of the process for the row (default host:pid). Warnings are caught with
    `warnings.catch_warnings`, which is process-wide: on a Dask worker running several
    tasks at once, a warning may land in another mesh's row.
    """
    if options.images and image_dir is None:
        raise ValueError("run_one: options.images needs an image_dir")
    t_start = time.perf_counter()
    row = _base_row(path, options, worker)
    seconds: dict[str, float] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            _compute(path, options, image_dir, row, seconds)
            row["status"] = "ok"
        except Exception as exc:  # a bad mesh is a row, whatever the exception
            row.update(status="error", error=describe_error(exc))
    seen: list[str] = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        if text not in seen:
            seen.append(text)
    row["warnings"] = seen
    seconds["total"] = time.perf_counter() - t_start
    row.update({f"seconds_{k}": v for k, v in seconds.items()})
    row["finished"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return row


def _compute(
    path: str, options: BatchOptions, image_dir: str | None, row: dict, seconds: dict
) -> None:
    import jax
    import numpy as np

    from .._geometry._mesh import load_mesh
    from .._search._best_view import best_view, build_model
    from .._soft._model import SoftModel

    t0 = time.perf_counter()
    row["sha256"] = file_sha256(path)
    mesh = load_mesh(path)
    row.update(faces=mesh.num_faces, vertices=int(len(mesh.vertices)))
    seconds["load"] = time.perf_counter() - t0
    with jax.enable_x64(options.x64):
        t0 = time.perf_counter()
        if options.samples is None:
            model = build_model(mesh, options.distance_factor)
        else:
            model = SoftModel.build(mesh, samples=options.samples, distance=options.distance_factor)
        seconds["build"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = best_view(
            mesh,
            options.measure,
            starts=options.starts,
            coarse=options.coarse,
            max_steps=options.max_steps,
            resolution=options.resolution,
            distance=options.distance_factor,
            model=model,
        )
        seconds["best_view"] = time.perf_counter() - t0
        if not (np.all(np.isfinite(res.eye)) and np.isfinite(res.exact_value)):
            raise BatchError(
                f"best view is not finite: eye {res.eye.tolist()}, exact {res.measure} "
                f"{res.exact_value}"
            )
        row.update(
            eye=res.eye.tolist(),
            direction=res.direction.tolist(),
            distance=float(res.distance),
            soft_value=float(res.value),
            exact_value=float(res.exact_value),
            exact_error=float(res.exact_error),
            converged=int(sum(s == "successful" for s in res.statuses)),
            # every exact value the search gives, and the error estimates of those that
            # carry one, each as "exact_<measure>" and "exact_<measure>_error"
            **{f"exact_{k}": float(res.exact[k]) for k in _registry.MEASURES if k in res.exact},
            **{
                f"exact_{k}_error": float(res.exact[f"{k}_error"]) for k in _registry.ERROR_MEASURES
            },
            exact_visible_faces=int(res.exact["visible_faces"]),
        )
        if options.select is not None:
            _select(mesh, model, options, row, seconds)
    if options.images and image_dir is not None:  # run_one checks that there is one
        _picture(mesh, res.view, image_dir, path, options, row, seconds)


def _picture(mesh, view, image_dir: str, path: str, options: BatchOptions, row, seconds) -> None:
    """Write the PNG of the best view ``view`` of ``path`` into ``image_dir`` (under a
    temporary name first), and its path into ``row``; `PictureError` if it cannot be."""
    from .._exact._render import save_image, shade

    t0 = time.perf_counter()
    target = image_path(image_dir, path, row["sha256"], options.key())
    folder, name = os.path.split(target)
    tmp = os.path.join(folder, f".{name}.{os.getpid()}.tmp.png")  # format from .png
    rgb = shade(mesh, view)
    try:
        os.makedirs(folder, exist_ok=True)
        save_image(tmp, rgb)
        os.replace(tmp, target)
    except OSError as exc:
        raise PictureError(f"cannot write the picture {target}: {exc}") from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    row["image"] = target
    seconds["image"] = time.perf_counter() - t0


def _select(mesh, model, options: BatchOptions, row: dict, seconds: dict) -> None:
    from .._search._select import select_views

    t0 = time.perf_counter()
    sel = select_views(
        mesh,
        options.select,
        candidates=options.candidates,
        distance=options.distance_factor,
        model=model,
        resolution=options.resolution,
    )
    seconds["select"] = time.perf_counter() - t0
    row.update(
        selected_eyes=sel.eyes.tolist(),
        selected_kl=float(sel.exact_kl),
        selected_kl_error=float(sel.exact_kl_error),
        selected_view_kl=[float(v) for v in sel.exact_values],
        selected_view_kl_error=[float(v) for v in sel.exact_errors],
    )
