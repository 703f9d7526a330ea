"""Memory: what a large computation will allocate, what this process can still have, and a
clear refusal, before allocating, of what will not fit.

"Available" is the least of three limits, each minus what is already in use: the system's
available memory (``MemAvailable`` in /proc/meminfo), the memory limit of the process's
control group (cgroup v2 ``memory.max``, v1 ``memory.limit_in_bytes``, at every level of
its hierarchy; usage counted without the reclaimable inactive file cache) and its
address-space limit (``ulimit -v``, RLIMIT_AS, minus the current ``VmSize``). Limits that
cannot be read (another OS) are left out; with none at all nothing is refused.

The estimates count the arrays each computation holds at its peak (per pixel, per view,
per face), plus `MARGIN` for what they do not list (small per-face arrays, the allocator's
overhead). They are checked against the peaks that tracemalloc measures
(tests/test_memory.py), so they need updating together with the code they describe. The
exact pass's estimate, which depends on its tile size and thread count, lives with that
pass (`vpq_jax._exact._view.exact_view_bytes`): this module imports nothing of the
package but its errors.
"""

from __future__ import annotations

import dataclasses
import os

from ._errors import VPQError

# Below this an estimate is not checked: reading the limits costs more than the risk.
CHECK_ABOVE = 64 * 2**20
_UNLIMITED = 2**62  # cgroup v1 reports "no limit" as a huge number (2^63 - page size)
MARGIN = 1.1  # the estimates' allowance for the allocations they do not count


class MemoryLimitError(VPQError):
    """A computation would need more memory than the process has available."""


@dataclasses.dataclass(frozen=True)
class Available:
    """Bytes this process can still allocate, and the limit that sets it."""

    bytes: int
    limit: str


# glibc's malloc serves a request below its mmap threshold from the heap, and raises the
# threshold (up to 32 MiB) to the size of each mmapped block that is freed; arrays of a
# few MB that one stage frees are then kept in the heap, fragmented, and the process's
# resident memory carries every stage's high-water mark into the next. `vpq` owns its
# process and fixes the threshold at `MMAP_THRESHOLD`: measured on the 1.31 M-face
# icosphere's best view, the exact pass's peak fell from 1.82 to 1.66 GB, the build's time
# unchanged within noise (a 1 MiB threshold cost it ~10 %: page faults of fresh mappings).
MMAP_THRESHOLD = 4 * 2**20
_M_MMAP_THRESHOLD = -3  # mallopt's parameter number (malloc.h)


def return_large_frees() -> bool:
    """Fix the C library's mmap threshold at `MMAP_THRESHOLD` (glibc's ``mallopt``), so
    that freed large arrays go back to the OS; False where that is not glibc's."""
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # no such C library function (macOS, Windows, musl)
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))


def format_bytes(n: float) -> str:
    """``1536 * 2**20`` -> ``"1.5 GiB"``."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


def available() -> Available | None:
    """The least of the limits described in the module docstring, or None if none can be
    read."""
    found = [x for x in (_meminfo(), _cgroup(), _address_space()) if x is not None]
    return min(found, key=lambda a: a.bytes) if found else None


def require(needed: int, what: str) -> None:
    """Raise `MemoryLimitError` if ``what`` (e.g. ``"an exact view of 512x512 pixels"``)
    needs ``needed`` bytes and the process has less available."""
    if needed <= CHECK_ABOVE:
        return
    have = available()
    if have is not None and needed > have.bytes:
        raise MemoryLimitError(
            f"{what} needs about {format_bytes(needed)} of memory, but only "
            f"{format_bytes(max(have.bytes, 0))} is available ({have.limit})"
        )


# -- the estimates ---------------------------------------------------------------------

# `sphere_points` (Fibonacci): index, z, angle, radius, the two products and a temporary
# while the (n, 3) float64 result is stacked, 72 bytes per point in all.
SPHERE_POINT_BYTES = 72


def sphere_points_bytes(n: int) -> int:
    """Peak bytes of ``sphere_points(n)``."""
    return with_margin(SPHERE_POINT_BYTES * int(n))


# `SoftModel.build` (`_soft._masks.MaskBuild`), which holds nothing of size (views x
# faces) but the masks: per face and sample view, the front mask (1 B) and, for an open
# mesh, the back mask (1 B), which the model then takes without a copy; per point and
# sample view, its visibility bit (1/8 B). Per point: the points and their faces (32 B);
# per casting thread, a chunk of at most `RAY_CHUNK` rays (40 B a ray, and ~50 B more in
# the ray caster's own copy, measured); while the points are
# sampled, their triangles and barycentric coordinates (`POINT_SAMPLING_BYTES`). Per face:
# the builder's tables (64 B) and the model's face tables (`FaceTable`: 24 rows, 192 B in
# float64, the worst case; its JAX arrays take the numpy buffer of `face_rows` without a
# copy). Per sample view, its direction and order (48 B).
MASK_BYTES = 2  # per face and sample view, open mesh
POINT_BYTES = 32
RAY_BYTES = 96
POINT_SAMPLING_BYTES = 240
BUILD_FACE_BYTES = 64 + 192
RAY_CHUNK = 1 << 16  # rays a thread of `_soft._masks` casts at once


def soft_build_bytes(faces: int, samples: int, points: int, threads: int = 2) -> int:
    """Peak bytes of ``SoftModel.build`` (the worst case: an open mesh, with back masks)."""
    f, m, p = int(faces), int(samples), int(points)
    sampling = POINT_SAMPLING_BYTES * p
    casting = (
        MASK_BYTES * m * f
        + m * ((p + 7) // 8)
        + POINT_BYTES * p
        + max(int(threads), 1) * RAY_BYTES * min(p, RAY_CHUNK)
        + BUILD_FACE_BYTES * f
    )
    return with_margin(48 * m + max(sampling, casting))


def with_margin(n: int) -> int:
    """``n`` bytes counted, plus `MARGIN` for what an estimate does not list."""
    return int(MARGIN * n)


def require_sphere_points(n: int) -> None:
    require(sphere_points_bytes(n), f"a sphere of {n} points")


def require_soft_build(faces: int, samples: int, points: int, threads: int = 2) -> None:
    require(
        soft_build_bytes(faces, samples, points, threads),
        f"a soft model of {faces} faces with {samples} sample views and {points} points",
    )


# -- the limits ------------------------------------------------------------------------


def _read(path: str) -> str | None:
    try:
        with open(path) as fh:
            return fh.read()
    except OSError:
        return None


def _kib_field(text: str | None, key: str) -> int | None:
    """``key: <n> kB`` of /proc/meminfo or /proc/self/status, in bytes."""
    for line in (text or "").splitlines():
        if line.startswith(key + ":"):
            try:
                return int(line.split()[1]) * 1024
            except (IndexError, ValueError):
                return None
    return None


def _meminfo() -> Available | None:
    free = _kib_field(_read("/proc/meminfo"), "MemAvailable")
    return None if free is None else Available(free, "the system's available memory")


def _address_space() -> Available | None:
    try:
        import resource
    except ImportError:  # not POSIX
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    used = _kib_field(_read("/proc/self/status"), "VmSize") or 0
    return Available(soft - used, "the address-space limit, ulimit -v")


def _int(text: str | None) -> int | None:
    try:
        return int((text or "").strip())
    except ValueError:  # "max", or nothing
        return None


def _stat(text: str | None, key: str) -> int:
    for line in (text or "").splitlines():
        name, _, value = line.partition(" ")
        if name == key:
            return _int(value) or 0
    return 0


def _cgroup() -> Available | None:
    """The tightest (limit - usage) over the process's control group and its ancestors."""
    best = None
    for folder, v2 in _cgroup_folders():
        files = (
            ("memory.max", "memory.current", "inactive_file")
            if v2
            else ("memory.limit_in_bytes", "memory.usage_in_bytes", "total_inactive_file")
        )
        limit = _int(_read(os.path.join(folder, files[0])))
        usage = _int(_read(os.path.join(folder, files[1])))
        if limit is None or usage is None or limit >= _UNLIMITED:
            continue
        usage -= _stat(_read(os.path.join(folder, "memory.stat")), files[2])
        if best is None or limit - usage < best:
            best = limit - usage
    return None if best is None else Available(best, "the control group's memory limit")


def _cgroup_folders() -> list[tuple[str, bool]]:
    """(folder, is v2) of the process's memory control group and of each ancestor up to
    the mount point of its hierarchy."""
    mounts = {}  # "v2" or "v1" -> (mount root within the hierarchy, mount point)
    for line in (_read("/proc/self/mountinfo") or "").splitlines():
        left, _, right = line.partition(" - ")
        fields, after = left.split(), right.split()
        if len(fields) < 5 or len(after) < 3:
            continue
        if after[0] == "cgroup2":
            mounts.setdefault("v2", (fields[3], fields[4]))
        elif after[0] == "cgroup" and "memory" in after[2].split(","):
            mounts.setdefault("v1", (fields[3], fields[4]))
    out = []
    for line in (_read("/proc/self/cgroup") or "").splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        kind = "v2" if parts[0] == "0" and parts[1] == "" else "v1"
        if kind == "v1" and "memory" not in parts[1].split(","):
            continue
        if kind not in mounts:
            continue
        root, point = mounts[kind]
        rel = os.path.relpath(parts[2], root) if parts[2].startswith(root) else "."
        folder = os.path.normpath(os.path.join(point, rel))
        if not os.path.isdir(folder):  # a namespaced view: the mount is the group itself
            folder = point
        while True:
            out.append((folder, kind == "v2"))
            if folder == point or len(folder) <= len(point):
                break
            folder = os.path.dirname(folder)
    return out
