"""Where a scan's coarse IR cross says the object's middle is, for its templates' centre."""

from __future__ import annotations

import math
from collections.abc import Sequence

from moc.errors import ConfigError
from moc.scan.calibration import Calibration
from moc.scan.range_calibration import line_centre_m
from moc.types import RangeSample

# The cross's middle replaces what appeared's centre when the two agree this well: farther
# off, one line crossed something else (a mug's handle pulls its run's middle out).
CROSS_AGREE_M = 0.01


def cross_centre_xy(
    lines: Sequence[Sequence[RangeSample]],
    calibration: Calibration,
    centre_xy_m: tuple[float, float],
    *,
    agree_m: float = CROSS_AGREE_M,
) -> tuple[float, float]:
    """The middle of the raised run each of the cross's two lines crossed (the line along
    the table's x gives x, the one along y gives y), when both runs lie clear of their
    lines' ends and the middle is within agree_m of centre_xy_m; else centre_xy_m.

    centre_xy_m is what appeared, seen by the camera; on a lab table it holds the object's
    shadow, a few millimetres off the object's axis. The registered frame sits on the
    templates' centre, and a near-symmetric object's servo can take its other turn (a tuna
    can's print is all that tells them apart): its estimate then lands twice the frame's
    offset from the axis away. A chord's middle is a centrally symmetric footprint's centre.
    """
    if len(lines) != 2:
        raise ConfigError(f"the coarse cross has 2 lines (along x, then y), got {len(lines)}")
    try:
        x_m, y_m = (
            line_centre_m(
                line,
                axis=axis,
                table_z_m=calibration.table_z_m,
                offset_m=calibration.range_offset_m,
                xy_offset_m=calibration.range_xy_offset_m,
            )[0]
            for axis, line in enumerate(lines)
        )
    except ConfigError:
        return centre_xy_m  # a line saw no raised run clear of its ends
    if math.dist((x_m, y_m), centre_xy_m) > agree_m:
        return centre_xy_m
    return float(x_m), float(y_m)
