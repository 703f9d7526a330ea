"""The meshes of a batch: INPUTs (mesh files, folders, manifests) expanded to a sorted,
de-duplicated list of absolute paths, before any work starts.

- A **mesh file** is taken if trimesh reads its extension (`trimesh.available_formats`).
- A **folder** is searched recursively for files whose extension is one of
  `folder_suffixes` (the 3D mesh formats trimesh reads here; archives, 2D drawings and
  point clouds are left out); other files are counted in `Inputs.ignored`, not silently.
- A **manifest** is a text file (``.txt`` or ``.lst``) of mesh files or folders, one a
  line; blank lines and lines starting with ``#`` are skipped; relative paths are relative
  to the manifest's folder. Manifests do not nest.

Every problem found here is a `BatchInputError` raised before any mesh is processed: a
missing path, a folder without meshes, an empty manifest, and an explicit file (on the
command line or in a manifest) whose extension trimesh cannot read. Problems inside a
mesh file (unreadable, empty, NaN) are found later and become error rows.
"""

from __future__ import annotations

import dataclasses
import os
from collections import Counter
from collections.abc import Iterable, Sequence

from .._errors import VPQError

MANIFEST_SUFFIXES = (".txt", ".lst")
# 3D mesh formats picked up by a folder scan, when trimesh can read them; explicit files
# may have any extension trimesh reads (e.g. .zip, .xyz; the latter loads as a point cloud
# and becomes an error row).
_FOLDER_FORMATS = ("3mf", "amf", "dae", "glb", "gltf", "obj", "off", "ply", "stl", "xaml")


class BatchInputError(VPQError):
    """An INPUT of a batch is missing, holds no meshes, or is not a mesh format."""


@dataclasses.dataclass(frozen=True)
class Inputs:
    """Expanded INPUTs.

    Attributes:
        paths: absolute real paths of the mesh files, sorted, each once.
        ignored: per extension (e.g. ``".mtl"``), files that folder scans passed over.
    """

    paths: tuple[str, ...]
    ignored: dict[str, int]

    def describe(self) -> str:
        """One line: the mesh count and what folder scans passed over."""
        text = f"{len(self.paths)} mesh file{'s' * (len(self.paths) != 1)}"
        if self.ignored:
            parts = ", ".join(
                f"{ext or '(no extension)'} {n}" for ext, n in sorted(self.ignored.items())
            )
            text += f" (folder scans passed over {sum(self.ignored.values())} other files: {parts})"
        return text


def readable_suffixes() -> frozenset[str]:
    """Extensions (lower case, with the dot) that trimesh can load."""
    import trimesh

    return frozenset(f".{f.lower()}" for f in trimesh.available_formats())


def folder_suffixes() -> frozenset[str]:
    """Extensions a folder scan takes: the 3D mesh formats trimesh can load here."""
    return frozenset(f".{f}" for f in _FOLDER_FORMATS) & readable_suffixes()


def _suffix(path: str) -> str:
    return os.path.splitext(path)[1].lower()


def expand_inputs(inputs: Sequence[str | os.PathLike[str]]) -> Inputs:
    """Expand mesh files, folders and manifests to the batch's mesh files (see module doc).

    Raises:
        BatchInputError: no INPUT, a missing path, a folder without mesh files, an empty
            manifest, a nested manifest or an explicit file of a format trimesh cannot read.
    """
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    if not inputs:
        raise BatchInputError("no INPUT given: pass mesh files, folders or a manifest")
    readable, scan = readable_suffixes(), folder_suffixes()
    found: set[str] = set()
    ignored: Counter[str] = Counter()
    for item in inputs:
        path = os.fspath(item)
        if not os.path.exists(path):
            raise BatchInputError(f"INPUT not found: {path}")
        if os.path.isfile(path) and _suffix(path) in MANIFEST_SUFFIXES:
            entries = list(_manifest(path))
            if not entries:
                raise BatchInputError(f"manifest {path} lists no paths")
            for where, entry in entries:
                found |= _one(entry, where, readable, scan, ignored, in_manifest=True)
        else:
            found |= _one(path, f"INPUT {path}", readable, scan, ignored, in_manifest=False)
    return Inputs(tuple(sorted(found)), dict(ignored))


def _manifest(path: str) -> Iterable[tuple[str, str]]:
    """``(where, path)`` for each entry of a manifest, relative paths made absolute."""
    base = os.path.dirname(os.path.abspath(path))
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except UnicodeDecodeError as exc:
        raise BatchInputError(f"manifest {path} is not UTF-8 text: {exc}") from exc
    for number, line in enumerate(lines, 1):
        entry = line.strip()
        if not entry or entry.startswith("#"):
            continue
        entry = os.path.expanduser(entry)
        yield f"manifest {path} line {number}", os.path.join(base, entry)


def _one(
    path: str,
    where: str,
    readable: frozenset[str],
    scan: frozenset[str],
    ignored: Counter[str],
    *,
    in_manifest: bool,
) -> set[str]:
    if not os.path.exists(path):
        raise BatchInputError(f"{where}: not found: {path}")
    if os.path.isdir(path):
        return _scan(path, where, scan, ignored)
    suffix = _suffix(path)
    if suffix in MANIFEST_SUFFIXES and in_manifest:
        raise BatchInputError(f"{where}: manifests do not nest ({path})")
    if suffix not in readable:
        raise BatchInputError(
            f"{where}: {path} is not a mesh format trimesh reads ({suffix or 'no extension'}); "
            f"mesh formats: {' '.join(sorted(readable))}; manifests end in "
            f"{' or '.join(MANIFEST_SUFFIXES)}"
        )
    return {os.path.realpath(path)}


def _scan(folder: str, where: str, scan: frozenset[str], ignored: Counter[str]) -> set[str]:
    found: set[str] = set()
    skipped: Counter[str] = Counter()
    for root, dirs, files in os.walk(folder, followlinks=False):
        dirs.sort()
        for name in files:
            if name.startswith("."):  # hidden: editor swap files, half-written temp files
                skipped["(hidden)"] += 1
            elif _suffix(name) in scan:
                found.add(os.path.realpath(os.path.join(root, name)))
            else:
                skipped[_suffix(name)] += 1
    if not found:
        raise BatchInputError(
            f"{where}: folder {folder} holds no mesh files (searched recursively for "
            f"{' '.join(sorted(scan))})"
        )
    ignored.update(skipped)
    return found
