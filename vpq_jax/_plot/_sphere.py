"""The viewpoint sphere coloured by a measure, as two opposite hemispheres side by side
(`vpq_jax._plot._common`, after Sbert et al. 2005, Fig. 2 c-d), and the soft-versus-exact
picture of `verify`."""

from __future__ import annotations

import os

import numpy as np
from jaxtyping import Float

from .._measures._registry import MAXIMISE, PIXEL_MEASURES
from ._common import draw_hemispheres, limits, measure_cmap, measure_unit, prepare, pyplot

_EXTRA_MARKERS = ("o", "D", "s", "^", "v", "P")


def plot_sphere(
    directions: Float[np.ndarray, "n 3"],
    values: Float[np.ndarray, " n"],
    *,
    label: str,
    path: str | os.PathLike[str],
    maximise: bool,
    title: str | None = None,
    marks: dict[str, np.ndarray] | None = None,
) -> None:
    """Save a picture of ``values`` over the viewpoint sphere.

    Args:
        directions: (n, 3) sample view directions (normalised here).
        values: (n,) the measure at each direction; non-finite samples are left out.
        label: the measure's name, for the colour bar.
        path: output image file (PNG usually).
        maximise: whether higher values are better; the best sample is starred, the worst
            crossed, and the colour map runs so that better is always brighter.
        title: figure title; a default names the measure and the sample count.
        marks: extra labelled (3,) directions to mark (e.g. an optimiser's result).
    """
    plt = pyplot()
    d, v = prepare(directions, values)
    best = int(np.argmax(v) if maximise else np.argmin(v))
    worst = int(np.argmin(v) if maximise else np.argmax(v))
    cmap = measure_cmap(plt, maximise)
    vmin, vmax = limits(v)

    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.6), dpi=110)
    marks_all = [
        (d[best], dict(marker="*", s=320, c="red", edgecolors="white"), "best"),
        (d[worst], dict(marker="X", s=150, c="white", edgecolors="black"), "worst"),
    ]
    for i, (name_i, vec) in enumerate((marks or {}).items()):
        marker = _EXTRA_MARKERS[i % len(_EXTRA_MARKERS)]
        style = dict(marker=marker, s=90, c=f"C{i + 1}", edgecolors="black")
        marks_all.append((np.asarray(vec, dtype=np.float64), style, name_i))
    im = draw_hemispheres(axes, d, v, cmap=cmap, vmin=vmin, vmax=vmax, marks=marks_all)

    bar = fig.colorbar(im, ax=axes, shrink=0.8, pad=0.03)
    bar.set_label(f"{label} ({'higher' if maximise else 'lower'} is better)")
    if not maximise:
        bar.ax.invert_yaxis()  # better values at the top, as for a maximised measure
    from matplotlib.lines import Line2D

    def handle(marker: str, size: float, colour: str) -> Line2D:
        return Line2D([], [], ls="none", marker=marker, ms=size, mfc=colour, mec="black")

    handles = [handle("*", 16, "red"), handle("X", 11, "white")]
    names = [f"best {label} = {v[best]:.4g}", f"worst {label} = {v[worst]:.4g}"]
    for i, name_i in enumerate(marks or {}):
        handles.append(handle(_EXTRA_MARKERS[i % len(_EXTRA_MARKERS)], 9, f"C{i + 1}"))
        names.append(name_i)
    fig.legend(
        handles,
        names,
        loc="lower center",
        ncol=len(names),
        frameon=False,
        bbox_to_anchor=(0.45, 0.0),
    )
    fig.suptitle(title or f"{label} over {len(v)} viewpoints", fontsize=13)
    fig.savefig(os.fspath(path), bbox_inches="tight")
    plt.close(fig)


def plot_verify(report, path: str | os.PathLike[str], *, measure: str = "kl") -> None:
    """Save the soft-versus-exact picture of a `VerifyReport`: three rows of the two
    hemispheres of `plot_sphere`, the exact pass and the soft model on one colour scale,
    then their difference (soft - exact) on a diverging scale centred at 0 (the exact best
    view starred and the soft model's best view circled on every row); and below them the
    difference per view, views in order of their exact value, with the exact values' own
    error estimate as a band around 0 (`plot_error_band`)."""
    plt = pyplot()
    d, exact, soft, error = _verify_values(report, measure)
    maximise = MAXIMISE[measure]
    pick = np.argmax if maximise else np.argmin
    best_exact, best_soft = int(pick(exact)), int(pick(soft))
    fig = plt.figure(figsize=(9.0, 16.0), dpi=110, layout="constrained")
    grid = fig.add_gridspec(4, 2, height_ratios=(1.0, 1.0, 1.0, 0.75))
    axes = np.array([[fig.add_subplot(grid[r, c]) for c in range(2)] for r in range(3)])
    _verify_spheres(plt, fig, axes, report, measure, d, exact, soft, (best_exact, best_soft))
    plot_error_band(fig.add_subplot(grid[3, :]), exact, soft, error, measure=measure)
    _verify_legend(fig, report, measure, exact, best_exact, best_soft)
    fig.savefig(os.fspath(path), bbox_inches="tight")
    plt.close(fig)


def _verify_values(report, measure: str):
    """The unit directions and the exact values, soft values and exact error estimates
    (None if there are none) of ``measure`` at the views where all are finite."""
    if measure not in report.soft or measure not in report.exact:
        raise ValueError(f"unknown measure {measure!r}: use one of {sorted(report.soft)}")
    soft = np.asarray(report.soft[measure], dtype=np.float64)
    exact = np.asarray(report.exact[measure], dtype=np.float64)
    error = report.exact.get(f"{measure}_error")
    dirs = np.asarray(report.directions, dtype=np.float64)
    keep = np.isfinite(soft) & np.isfinite(exact) & np.all(np.isfinite(dirs), axis=1)
    d, exact = prepare(dirs[keep], exact[keep])  # keeps every row: directions are unit
    error = None if error is None else np.asarray(error, dtype=np.float64)[keep]
    return d, exact, soft[keep], error


def _verify_spheres(plt, fig, axes, report, measure: str, d, exact, soft, best) -> None:
    """`plot_verify`'s three rows of hemispheres (exact, soft, soft - exact) on ``axes``
    (3 x 2), the exact and soft best views (indices ``best``) marked on each, and their
    colour bars."""
    maximise = MAXIMISE[measure]
    err = soft - exact
    marks = [
        (d[best[0]], dict(marker="*", s=320, c="red", edgecolors="white"), "exact best"),
        (
            d[best[1]],
            dict(marker="o", s=110, facecolors="none", edgecolors="magenta", linewidths=2.2),
            "soft best",
        ),
    ]
    unit = measure_unit(measure)
    better = "higher" if maximise else "lower"
    cmap = measure_cmap(plt, maximise)
    vmin, vmax = limits(np.concatenate([exact, soft]))
    span = float(np.abs(err).max())
    span = span if span > 0 else 1e-12
    diverging = plt.get_cmap("RdBu_r").with_extremes(bad=(0, 0, 0, 0))
    rows = (
        (f"exact ({_exact_kind(report, measure)})", exact, cmap, vmin, vmax),
        (f"soft model ({report.samples} sample views)", soft, cmap, vmin, vmax),
        (f"error: soft − exact (mean {err.mean():+.3g})", err, diverging, -span, span),
    )
    images = []
    for row, (name, values, cm, lo, hi) in zip(axes, rows, strict=True):
        images.append(
            draw_hemispheres(
                row, d, values, cmap=cm, vmin=lo, vmax=hi, marks=marks, prefix=f"{name}\n"
            )
        )
    bar = fig.colorbar(images[0], ax=axes[:2, :].ravel().tolist(), shrink=0.8)
    bar.set_label(f"{measure} ({unit}; {better} is better)")
    if not maximise:
        bar.ax.invert_yaxis()  # better at the top, as in plot_sphere
    ebar = fig.colorbar(images[2], ax=axes[2, :].ravel().tolist(), shrink=0.8)
    ebar.set_label(f"soft − exact {measure} ({unit}; red: soft too high)")


def _verify_legend(fig, report, measure: str, exact, best_exact: int, best_soft: int) -> None:
    """`plot_verify`'s legend of the two best views and its title with the statistics."""
    from matplotlib.lines import Line2D

    st = report.stats.get(measure, {})
    handles = [
        Line2D([], [], ls="none", marker="*", ms=16, mfc="red", mec="black"),
        Line2D([], [], ls="none", marker="o", ms=10, mfc="none", mec="magenta", mew=2.2),
    ]
    names = [
        f"exact best {measure} = {exact[best_exact]:.4g}",
        f"soft best view (exact {measure} = {exact[best_soft]:.4g})",
    ]
    fig.legend(handles, names, loc="outside lower center", ncol=2, frameon=False)
    summary = ", ".join(
        text
        for key, text in (
            ("rho", f"Spearman ρ = {st.get('rho', np.nan):.4f}"),
            ("median_rel", f"median rel. error {st.get('median_rel', np.nan):.2e}"),
            ("p95_rel", f"p95 {st.get('p95_rel', np.nan):.2e}"),
            ("regret_pct", f"regret = {st.get('regret_pct', np.nan):.2f} % of range"),
        )
        if key in st
    )
    fig.suptitle(
        f"{report.mesh} ({report.faces} faces): soft vs exact {measure} over "
        f"{len(exact)} viewpoints\n{summary}",
        fontsize=13,
    )


def _exact_kind(report, measure: str) -> str:
    """The exact values of ``measure`` in a `VerifyReport`: converged, or from an item
    buffer (always so for the heuristic, which is defined on pixels)."""
    if report.resolution == "auto" and measure not in PIXEL_MEASURES:
        return "converged"
    return f"{report.image_resolution}² item buffer"


def plot_error_band(ax, exact, soft, error, *, measure: str) -> None:
    """On ``ax``, per view (in order of the exact value), on a log scale: the soft model's
    relative error |soft - exact| / |exact| (dots) and, as a band up from the bottom, the
    exact value's own relative error estimate ``error`` / |exact| (a note instead where
    there is none: the heuristic is defined on the image's pixels). Where the dots stand
    clear of the band, the difference is the soft model's and not the reference's."""
    order = np.argsort(exact, kind="stable")
    x = np.arange(len(order))
    den = np.maximum(np.abs(exact[order]), np.finfo(np.float64).tiny)
    rel = np.abs(soft - exact)[order] / den
    shown = rel > 0
    ax.scatter(
        x[shown], rel[shown], s=5, c="C0", zorder=3, label="soft model: |soft − exact| / |exact|"
    )
    floor = rel[shown].min() if shown.any() else 1e-6
    if error is not None:
        band = np.asarray(error, np.float64)[order] / den
        ok = np.isfinite(band) & (band > 0)
        if ok.any():
            floor = min(floor, band[ok].min())
            ax.fill_between(
                x,
                floor / 3,
                np.where(ok, band, np.nan),
                color="C1",
                alpha=0.5,
                lw=0,
                label="exact value's own error estimate / |exact|",
            )
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor / 3)
    ax.set_xlim(-0.5, len(order) - 0.5)
    ax.set_xlabel(f"views in order of their exact {measure}")
    ax.set_ylabel("relative error")
    ax.grid(alpha=0.3)
    if error is None:
        ax.set_title(f"{measure}: no exact error estimate (it is defined on pixels)", fontsize=10)
    else:
        ax.set_title(f"{measure}: the soft model's error and the exact pass's own", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
