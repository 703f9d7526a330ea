"""The ``vpq`` command line: the parser, the dispatch to one command module each
(`_measure`, `_sphere`, `_verify`, `_best_view`, `_select`, `_demo`, `_path`, `_smooth`,
`_batch`; what they share is in `_common`), and `main`.

Heavy imports (jax, trimesh, matplotlib, the vpq_jax internals) happen inside the command
functions so that ``vpq --help`` is fast. Bad input ends in one line ``vpq: error: ...`` on
stderr and exit code 2; outputs are written to a temporary directory inside the output
directory and moved into place only once everything has been computed and written.
Ctrl-C (SIGINT) and SIGTERM (``timeout``, ``kill``, a batch system) both stop a command the
same way, removing its temporary directory: exit code 130 after Ctrl-C, 143 after SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from typing import NoReturn

from .._internal import hard_exit
from .._memory import return_large_frees
from .._state import collect_rarely
from . import (
    _batch,
    _best_view,
    _demo,
    _measure,
    _path,
    _select,
    _smooth,
    _sphere,
    _verify,
)
from ._common import signals

# in the order of ``vpq --help``
COMMANDS = (_measure, _sphere, _verify, _best_view, _select, _demo, _path, _smooth, _batch)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C
EXIT_TERMINATED = 143  # 128 + SIGTERM


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors, ``vpq: error: <message>``, exit code 2."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see '{self.prog} --help')")


class _UsageError(Exception):
    pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vpq`` command with ``argv`` (``sys.argv[1:]`` by default); return the exit
    code: 0 on success, 2 on bad input, 130 after Ctrl-C, 143 after SIGTERM."""
    if argv is None:  # the process is the command's (`_memory.return_large_frees`,
        return_large_frees()  # `_state.collect_rarely`)
        collect_rarely()
    with signals() as state:
        try:
            code = _main(argv)
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM, wherever it arrives
            code = _interrupted(state.terminated)
    if argv is None:
        # The process ends here (the `vpq` script, `python -m vpq_jax._cli`), its outputs
        # in place and its clean-up done, so it ends without the interpreter's teardown:
        # - an interrupted jit call can leave XLA compiling in a thread of its own, and
        #   the teardown then destroys the JAX client under it (a segmentation fault,
        #   seen 1 run in 8);
        # - after a finished command the teardown (the cyclic collector over the heap of
        #   jax, trimesh and matplotlib, then XLA's and MLIR's contexts destroyed) took
        #   1.1-1.35 s of a cold `vpq best-view lucy.obj`.
        hard_exit(_flushed(code))
    return code


def _flushed(code: int) -> int:
    """Flush stdout and stderr; ``code``, or 120 (as the interpreter's own teardown
    reports it) if stdout could not take what was written to it (a closed pipe)."""
    try:
        sys.stdout.flush()
    except OSError:
        code = code or 120
    try:
        sys.stderr.flush()
    except OSError:
        pass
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
        epilog="MESH is a mesh file (any format trimesh reads) or "
        "demo:mug / demo:blocks / demo:town.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add(sub)
    parser.set_defaults(uses_jax=True)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vpq_jax")
    except PackageNotFoundError:
        return "0.0.0"


if __name__ == "__main__":
    sys.exit(main())
