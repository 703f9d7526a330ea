"""Shared helpers for the benchmark scripts in ``bench/``: timing, medians, markdown tables,
and the mesh set (the real meshes of ``../shared/meshes`` or generated stand-ins).

Import from a bench script with ``from _common import ...`` (``python bench/x.py`` puts
``bench/`` on ``sys.path``).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# /work/main/bench/_common.py -> parents[2] = /work -> /work/shared/meshes
SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"

# The benchmark set, smallest first: file name and its face count (read with process=False).
REAL_MESHES: tuple[tuple[str, int], ...] = (
    ("unit_cube.stl", 12),
    ("mug.obj", 524),
    ("quadknot.obj", 2880),
    ("chair_model24765.obj", 3006),
    ("trimesh_bunny.ply", 16301),
    ("armadillo.obj", 86482),
    ("lucy.obj", 99970),
    ("igea_from_tristrips.ply", 268686),
)


def _generated() -> tuple[tuple[str, int, Callable[[], Any]], ...]:
    import trimesh

    c = trimesh.creation
    return (
        ("box", 12, lambda: c.box()),
        *(
            (f"icosphere{s}", 20 * 4**s, (lambda s=s: c.icosphere(subdivisions=s)))
            for s in range(2, 7)
        ),
        # 2 * 512 * 256 = 262144 faces, the size of the largest real mesh
        (
            "torus512x256",
            2 * 512 * 256,
            lambda: c.torus(1.0, 0.3, major_sections=512, minor_sections=256),
        ),
    )


@dataclass
class MeshSpec:
    """One benchmark mesh: ``load()`` returns a `vpq_jax.Mesh` (timed by the caller)."""

    name: str
    faces: int  # expected face count (for ordering and --quick)
    load: Callable[[], Any]
    source: str  # file path or "trimesh.creation"


def mesh_specs(meshes_dir: str | Path | None = None, *, quick: bool = False) -> list[MeshSpec]:
    """The benchmark meshes, smallest first.

    The real meshes of ``meshes_dir`` (default `SHARED_MESHES`) when that directory exists
    (files missing from it are skipped), otherwise meshes generated with `trimesh.creation`
    over the same range of face counts. ``quick`` keeps the three smallest.
    """
    import vpq_jax

    d = Path(meshes_dir) if meshes_dir is not None else SHARED_MESHES
    specs: list[MeshSpec] = []
    if d.is_dir():
        for fname, nf in REAL_MESHES:
            p = d / fname
            if p.is_file():
                specs.append(MeshSpec(fname, nf, (lambda p=p: vpq_jax.load_mesh(p)), str(p)))
    if not specs:
        for name, nf, make in _generated():
            specs.append(
                MeshSpec(
                    name,
                    nf,
                    (lambda make=make, name=name: vpq_jax.load_mesh(make(), name=name)),
                    "trimesh.creation",
                )
            )
    specs.sort(key=lambda s: s.faces)
    return specs[:3] if quick else specs


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, float]:
    """``(fn(*args, **kwargs), seconds)``."""
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t


class Stopwatch:
    """Accumulate wall-clock intervals: ``with sw: ...`` appends one duration to ``sw.times``."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self._t = 0.0

    def __enter__(self) -> Stopwatch:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.times.append(time.perf_counter() - self._t)

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` with every call timed into this stopwatch."""

        def inner(*args: Any, **kwargs: Any) -> Any:
            with self:
                return fn(*args, **kwargs)

        return inner

    def reset(self) -> None:
        self.times.clear()

    @property
    def total(self) -> float:
        return float(sum(self.times))

    @property
    def median(self) -> float:
        return median(self.times)


def median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs)) if len(xs) else float("nan")


def fmt_s(x: float) -> str:
    """Seconds: 3 significant digits from 1 s, 4 decimals down to 1 ms, then scientific."""
    if x != x:  # nan
        return "-"
    if x >= 1:
        return f"{x:.3g}" if x < 1000 else f"{x:.0f}"
    if x >= 1e-3:
        return f"{x:.4f}"
    return f"{x:.2e}"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table; numbers right-aligned, text left-aligned."""
    cells = [[str(c) for c in r] for r in rows]
    widths = [max([len(h), *(len(r[i]) for r in cells)]) for i, h in enumerate(headers)]
    numeric = [
        all(_is_number(r[i]) for r in cells) if cells else False for i in range(len(headers))
    ]

    def line(vals: Sequence[str]) -> str:
        return (
            "| "
            + " | ".join(
                v.rjust(w) if n else v.ljust(w)
                for v, w, n in zip(vals, widths, numeric, strict=True)
            )
            + " |"
        )

    sep = (
        "|"
        + "|".join(
            ("-" * (w + 1) + ":") if n else ("-" * (w + 2))
            for w, n in zip(widths, numeric, strict=True)
        )
        + "|"
    )
    return "\n".join([line(headers), sep, *(line(r) for r in cells)])


def _is_number(s: str) -> bool:
    if s == "-":
        return True
    try:
        float(s)
    except ValueError:
        return False
    return True


VPQ_CODE = "import sys; from vpq_jax._cli import main; sys.exit(main())"


def run_vpq(
    args: Sequence[str], env: dict | None = None, src: Path | None = None
) -> tuple[float, int]:
    """(wall seconds, peak resident bytes) of ``vpq ARGS`` in a fresh process, with the
    checkout ``src`` first on its path if given. It runs outside any checkout (the current
    directory comes first on a ``-c`` path and would shadow ``src``); a failure ends the
    bench with the command's error output. Python may write its bytecode cache, as after
    an installation (a shell with PYTHONDONTWRITEBYTECODE set would otherwise compile an
    editable checkout's modules afresh in every process: ~0.5 s of a cold best view)."""
    env = dict(os.environ if env is None else env)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-c", VPQ_CODE, *args], env=env, stdout=subprocess.DEVNULL,
            stderr=err, cwd=tempfile.gettempdir(),
        )  # fmt: skip
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            raise SystemExit(f"vpq {' '.join(args)} failed:\n{err.read().decode()}")
    return wall, usage.ru_maxrss * 1024
