"""``vpq measure``: the measures of one view, as lines or one JSON object."""

from __future__ import annotations

import argparse

from .._json import dumps, no_negative_zero
from .._measures._registry import VIEW_ORDER
from . import _common
from ._common import add_command, add_resolution, parse_vector, resolution_text, with_error


def add(sub) -> None:
    p = add_command(
        sub, "measure", help="measures of one view", description="Measures of one view."
    )
    p.add_argument("--eye", required=True, help="camera position x,y,z (e.g. --eye=-3,1,2)")
    add_resolution(p)
    p.add_argument("--fov", type=float, default=None, help="full fov in degrees (default: fit)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    eye = parse_vector(args.eye)
    mesh = _common.load(args.mesh)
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
    for key in VIEW_ORDER:
        print(f"  {key:<20}{with_error(res[key], res.get(f'{key}_error'))}")
    print(f"  {'visible_faces':<20}{res['visible_faces']}")
    return 0


def _fov_text(fov: float) -> str:
    """The fov in degrees to 4 significant digits, or more where 4 would round it up to the
    bound of the valid range, (0, 179) (178.96 is not "179")."""
    for digits in range(4, 18):
        text = f"{fov:.{digits}g}"
        if fov >= 179.0 or float(text) < 179.0:
            return text
    return repr(fov)
