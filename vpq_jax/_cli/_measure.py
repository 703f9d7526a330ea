"""``vpq measure``: the measures of one view, as lines or one JSON object."""

from __future__ import annotations

import argparse

from .._errors import VPQError
from .._geometry._pose import DEFAULT_FOV
from .._json import dumps, no_negative_zero
from .._measures._registry import VIEW_ORDER
from . import _common
from ._common import add_command, add_resolution, parse_vector, resolution_text, with_error


def add(sub) -> None:
    p = add_command(
        sub, "measure", help="measures of one view", description="Measures of one view."
    )
    p.add_argument("--eye", required=True, help="camera position x,y,z (e.g. --eye=-3,1,2)")
    p.add_argument(
        "--direction",
        default=None,
        help="viewing direction dx,dy,dz: the eye is then a pose anywhere in free space, "
        f"with a fov of {DEFAULT_FOV:g} degrees unless given (default: look at the centre "
        "from outside the bounding sphere)",
    )
    p.add_argument(
        "--clearance",
        type=float,
        default=None,
        help="with --direction: least distance from the eye to any surface, in the mesh's "
        "units (default: 0.5 %% of the bounding radius)",
    )
    add_resolution(p)
    p.add_argument("--fov", type=float, default=None, help="full fov in degrees (default: fit)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    eye = parse_vector(args.eye)
    direction = None if args.direction is None else parse_vector(args.direction, "--direction")
    if direction is None and args.clearance is not None:
        raise VPQError("--clearance applies to a pose: give --direction too")
    mesh = _common.load(args.mesh)
    view = _view(mesh, eye, direction, args)
    import vpq_jax

    res = vpq_jax.view_measures(mesh, view)  # with "<measure>_error" estimates
    if args.json:
        extra = {
            "eye": eye,
            **({} if direction is None else {"direction": view.camera.forward.tolist()}),
            "fov": view.fov,
            "resolution": args.resolution,
            "image_resolution": view.resolution,  # pixel counts and the heuristic
            "converged": view.converged,
        }
        print(dumps({**res, **extra, "faces": mesh.num_faces, "mesh": mesh.name}))
        return 0
    looks = [round(float(x), 6) for x in view.camera.forward]
    print(
        f"{mesh.name}: {mesh.num_faces} faces, eye {eye}"
        + ("" if direction is None else f", direction {looks}")
        + f", fov {_fov_text(view.fov)} degrees, "
        f"{resolution_text(args.resolution, view.resolution)}"
    )
    res = no_negative_zero(res)
    for key in VIEW_ORDER:
        print(f"  {key:<20}{with_error(res[key], res.get(f'{key}_error'))}")
    print(f"  {'visible_faces':<20}{res['visible_faces']}")
    return 0


def _view(mesh, eye: list[float], direction: list[float] | None, args: argparse.Namespace):
    """The exact view of ``vpq measure``: from a free-space `Pose` when a direction is
    given, else looking at the centre from outside the bounding sphere."""
    import numpy as np

    import vpq_jax

    if direction is None:
        return vpq_jax.exact_view(mesh, np.array(eye), resolution=args.resolution, fov=args.fov)
    pose = vpq_jax.Pose(eye, direction, fov=DEFAULT_FOV if args.fov is None else args.fov)
    return vpq_jax.exact_view(mesh, pose, resolution=args.resolution, clearance=args.clearance)


def _fov_text(fov: float) -> str:
    """The fov in degrees to 4 significant digits, or more where 4 would round it up to the
    bound of the valid range, (0, 179) (178.96 is not "179")."""
    for digits in range(4, 18):
        text = f"{fov:.{digits}g}"
        if fov >= 179.0 or float(text) < 179.0:
            return text
    return repr(fov)
