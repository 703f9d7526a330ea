"""The API's shared conventions (issue 16): the measure registry, the one progress
convention (`vpq_jax._progress.reporter`) and the old spellings of renamed arguments
(`vpq_jax._compat.renamed`).

Reference values: the registry's tuples against the tuples the modules held before the
redesign (copied here from git revision 0b74f97, where each module wrote its own), since
their orders are the orders of JSON keys, table rows and results columns.
"""

import io

import pytest

from vpq_jax._compat import renamed
from vpq_jax._measures import _registry as reg
from vpq_jax._progress import Progress, reporter

# (registry name, the tuple at 0b74f97, where it was)
BEFORE = [
    ("MEASURES", ("kl", "entropy", "entropy_background", "heuristic", "vmi"), "_best_view"),
    ("SEARCH_MEASURES", ("kl", "entropy", "entropy_background", "heuristic", "vmi"), "_cli_views"),
    ("VIEW_MEASURES", ("kl", "entropy", "entropy_background", "heuristic"), "_cli"),
    ("EXACT_MEASURES", ("entropy", "entropy_background", "kl", "heuristic"), "_sweep"),
    ("SOFT_MEASURES", ("entropy", "entropy_background", "kl", "heuristic"), "_soft"),
    ("ERROR_MEASURES", ("entropy", "entropy_background", "kl"), "_sweep"),
    ("VERIFY_MEASURES", ("entropy", "kl", "entropy_background", "heuristic"), "_verify"),
    ("PATH_MEASURES", ("kl", "entropy"), "_path"),
    ("SOLID_ANGLE_MEASURES", ("entropy", "entropy_background", "kl"), "_best_view._GROUPS[0]"),
    ("PIXEL_MEASURES", ("heuristic",), "_best_view._GROUPS[1]"),
]


@pytest.mark.parametrize("name, before, where", BEFORE)
def test_registry_keeps_each_modules_order(name, before, where):
    assert getattr(reg, name) == before, f"{name} differs from {where} before the redesign"


def test_registry_goals_are_the_papers():
    """Sbert et al. 2005: entropy (with or without background) and the heuristic are
    maximised, KL and VMI minimised; `vq.MAXIMISE` is the registry's."""
    import vpq_jax as vq

    assert reg.MAXIMISE == {
        "entropy": True,
        "entropy_background": True,
        "kl": False,
        "heuristic": True,
        "vmi": False,
    }
    assert vq.MAXIMISE == reg.MAXIMISE
    assert [reg.goal_sign(n) for n in ("kl", "entropy")] == [1.0, -1.0]
    assert reg.REGISTRY["kl"].error and not reg.REGISTRY["heuristic"].error
    assert not reg.REGISTRY["vmi"].per_view


def test_registry_rejects_unknown_names():
    with pytest.raises(ValueError, match="measure must be one of 'kl', 'entropy'.*got 'klx'"):
        reg.measure("klx")
    with pytest.raises(ValueError, match="got 'heuristic'"):
        reg.measure("heuristic", among=reg.PATH_MEASURES)


def test_reporter_passes_the_three_argument_form_through():
    seen = []

    def report(stage, done, total):
        seen.append((stage, done, total))

    r = reporter(report)
    r("search", 0, 0)
    r("exact", 3, 5)
    assert seen == [("search", 0, 0), ("exact", 3, 5)]


def test_reporter_keeps_the_old_conventions():
    """A one-argument callback (the searches' stage names) hears each stage start; a
    two-argument one (the sweeps' (done, total)) hears the steps."""
    stages, steps = [], []
    one, two = reporter(stages.append), reporter(lambda done, total: steps.append((done, total)))
    for r in (one, two):
        r("build", 0, 0)
        r("exact", 0, 2)
        r("exact", 1, 2)
        r("exact", 2, 2)
    assert stages == ["build", "exact"]
    assert steps == [(0, 2), (1, 2), (2, 2)]


@pytest.mark.parametrize("off", [None, False])
def test_reporter_off_is_silent(off, capsys):
    reporter(off)("exact", 1, 2)
    assert capsys.readouterr() == ("", "")


def test_reporter_rejects_what_is_not_a_callback():
    with pytest.raises(TypeError, match="progress must be None, a bool or a callable, got 3"):
        reporter(3)


def test_progress_bar_takes_both_call_forms():
    a, b = io.StringIO(), io.StringIO()
    Progress(4, "x", stream=a)(2, 4)
    Progress(4, "x", stream=b)("x", 2, 4)
    assert a.getvalue() == b.getvalue() and "2/4" in a.getvalue()


def test_renamed_accepts_the_old_keyword_and_refuses_both():
    @renamed(distance_factor="distance")
    def f(x, *, distance=3.0):
        return x * distance

    assert f(2, distance_factor=4.0) == f(2, distance=4.0) == 8.0
    assert f(2) == 6.0
    with pytest.raises(TypeError, match=r"f\(\) got both distance= and its old spelling"):
        f(2, distance=1.0, distance_factor=2.0)


# `vpq_jax.__all__` at git revision 0b74f97, before the redesign (its `_EXPORTS` keys)
PUBLIC_BEFORE = [
    "BatchOptions", "BatchResult", "BestView", "Camera", "CameraError", "CameraPath",
    "DEFAULT_DISTANCE_FACTOR", "DegenerateFacesWarning", "EmptyViewError", "ExactRenderer",
    "ExactView", "LocalPool", "MAXIMISE", "Mesh", "MeshError", "PathWeights", "Selection",
    "SoftModel", "VPQError", "VerifyReport", "batch", "best_view", "camera_path", "demo_mesh",
    "enable_compilation_cache", "entropy", "exact_sweep", "exact_view", "exact_views",
    "heuristic", "kl", "load_mesh", "make_camera", "mixture_kl", "read_results",
    "select_views", "smooth_path", "sphere_points", "verify", "view_measures", "viewpoints",
    "vmi",
]  # fmt: skip


@pytest.mark.parametrize("name", PUBLIC_BEFORE)
def test_public_names_before_the_redesign_still_resolve(name):
    import vpq_jax as vq

    assert name in vq.__all__
    value = getattr(vq, name)
    assert getattr(value, "__module__", "vpq_jax").startswith("vpq_jax")


def test_the_console_script_target_resolves():
    """pyproject's ``vpq = "vpq_jax._cli:main"`` still names the CLI's main."""
    import importlib
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    module, _, attr = project["project"]["scripts"]["vpq"].partition(":")
    from vpq_jax._cli._main import main

    assert getattr(importlib.import_module(module), attr) is main
