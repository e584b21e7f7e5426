"""The localizers compared on the final view: ours, its ablations and the reference search."""

from __future__ import annotations

import time
from collections.abc import Callable

from moc.errors import LocalizationError
from moc.geometry import Pose
from moc.model import RegistrationCrop
from moc.perception.registration import Localizer, RegistrationConfig
from moc.robot.interface import Robot

from .scoring import yaw_modulo_deg

ABLATIONS: dict[str, RegistrationConfig] = {
    "ours": RegistrationConfig(),
    "gray": RegistrationConfig(channels="gray"),  # the default before the shading mode
    "no_tie_break": RegistrationConfig(tie_margin=0.0),
    "tie_wedge_0.03": RegistrationConfig(tie_criterion="wedge", tie_margin=0.03),
    "tie_colour": RegistrationConfig(tie_criterion="colour"),
    "no_subpixel": RegistrationConfig(subpixel=False),
    "coarse_72": RegistrationConfig(coarse_rotations=72),
    "square_support": RegistrationConfig(support="square"),
    "reference_37x3": RegistrationConfig(
        search="exhaustive", coarse_rotations=37, subpixel=False, support="circle"
    ),
}


def final_view_ablations(
    robot: Robot,
    crop: RegistrationCrop,
    score: Callable[[Pose], tuple[float, float]],
    scored_order: int,
    localizers: dict[str, Localizer],
) -> dict[str, dict[str, float]]:
    """Each localizer on the final view (camera straight over the object): errors and time."""
    final_image = robot.camera()
    out = {}
    for key, loc in localizers.items():
        t1 = time.perf_counter()
        try:
            reg = loc.locate(final_image, [crop])
            pe, ye_raw = score(reg.table_T_object(yaw_if_undefined_rad=reg.camera_yaw_rad))
            ye_mod = yaw_modulo_deg(ye_raw, scored_order)
            ye = float("nan") if ye_mod is None else ye_mod
        except LocalizationError:
            pe, ye = float("nan"), float("nan")
        out[f"final_view_{key}"] = {
            "pos_err_mm": pe,
            "yaw_err_deg": ye,
            "ms": 1000 * (time.perf_counter() - t1),
        }
    return out
