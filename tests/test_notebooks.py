"""The notebooks in notebooks/ run top to bottom with their FAST settings (what CI runs) and
are committed without outputs.

Each notebook is executed by nbclient in a fresh python3 kernel (jupyter_client starts it
with this interpreter, ``sys.executable``), with the working directory notebooks/ and
``VPQ_NOTEBOOK_FAST=1``, JAX's persistent compilation cache off, and the Agg backend; any
cell error fails the test. The notebooks hold checks of their own (asserts with margins on
the numbers they discuss), so a conclusion that stops holding fails here too.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (test extra)")
nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (test extra)")

import vpq_jax  # noqa: E402

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
CELL_TIMEOUT = 180  # seconds per cell; a whole notebook takes under two minutes in FAST


def _env() -> dict[str, str]:
    """The kernel's environment: FAST settings, no compilation cache, no display, and the
    vpq_jax under test first on the path."""
    source = str(Path(vpq_jax.__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (source, os.environ.get("PYTHONPATH", "")) if p)
    return {
        **os.environ,
        "VPQ_NOTEBOOK_FAST": "1",
        "VPQ_COMPILATION_CACHE": "0",
        "MPLBACKEND": "Agg",
        "PYTHONPATH": path,
    }


def _run(nb) -> None:
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    client.execute(env=_env())


def test_the_six_notebooks_are_there() -> None:
    assert [p.name for p in PATHS] == [
        "01_measures.ipynb",
        "02_best_view.ipynb",
        "03_view_selection.ipynb",
        "04_camera_paths.ipynb",
        "05_verification.ipynb",
        "06_walkthrough.ipynb",
    ]


def test_kernel_runs_this_python_and_this_vpq_jax() -> None:
    """The notebooks' kernel is this interpreter and imports the vpq_jax under test."""
    import sys

    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell(
            "import os, sys, vpq_jax\nprint(sys.executable)\nprint(vpq_jax.__file__)\n"
            "print(os.getcwd())"
        )
    ]
    _run(nb)
    lines = nb.cells[0].outputs[0]["text"].split()
    assert Path(lines[0]).resolve() == Path(sys.executable).resolve()
    assert Path(lines[1]).resolve() == Path(vpq_jax.__file__).resolve()
    assert Path(lines[2]).resolve() == NOTEBOOKS


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_committed_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name} cell {i} has outputs"
            assert cell.execution_count is None, f"{path.name} cell {i} has an execution count"


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_runs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    _run(nb)  # raises CellExecutionError (with the cell and its traceback) on any error
