"""Registration: where is a scanned object now, as (x, y, θ) of the frame its crops fix?

One concept a module: frames (pixel rays, planar poses, registered frames, making
registration crops), config (RegistrationConfig), prepare (images, masks and static-table
weights for NCC), match (candidate poses, rotated templates, sub-pixel peaks), localizer
(Registration, Localizer), turns (telling a near-symmetric view's turns apart), templates
(which template to servo with, texture height) and symmetry (rotational symmetry of a
template, centring on its axis). The names below are the package's API; import them from
moc.perception.registration.
"""

from moc.perception.registration.config import (
    CHANNEL_MODES,
    SEARCH_MODES,
    SUPPORT_MODES,
    TIE_CRITERIA,
    RegistrationConfig,
)
from moc.perception.registration.footprint import (
    OTHER_TABLE_EDGE_PX,
    SAME_TABLE_EDGE_PX,
    footprint_weights,
)
from moc.perception.registration.frames import (
    make_registration_crop,
    pixel_ray_table,
    planar_pose,
    registered_frame,
)
from moc.perception.registration.localizer import Localizer, Registration
from moc.perception.registration.prior import SearchPrior
from moc.perception.registration.symmetry import (
    SymmetryConfig,
    SymmetryEstimate,
    centre_on_symmetry,
    confirm_symmetry,
    detect_rotational_symmetry,
)
from moc.perception.registration.templates import (
    SERVO_MAX_CUT,
    object_cut_fraction,
    servo_template,
    texture_height_m,
)

__all__ = [
    "CHANNEL_MODES",
    "OTHER_TABLE_EDGE_PX",
    "SAME_TABLE_EDGE_PX",
    "SEARCH_MODES",
    "SERVO_MAX_CUT",
    "SUPPORT_MODES",
    "TIE_CRITERIA",
    "Localizer",
    "Registration",
    "RegistrationConfig",
    "SearchPrior",
    "SymmetryConfig",
    "SymmetryEstimate",
    "centre_on_symmetry",
    "confirm_symmetry",
    "detect_rotational_symmetry",
    "footprint_weights",
    "make_registration_crop",
    "object_cut_fraction",
    "pixel_ray_table",
    "planar_pose",
    "registered_frame",
    "servo_template",
    "texture_height_m",
]
