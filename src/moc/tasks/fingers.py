"""Which fingers a model's grasps are for: grasps fitted per finger slot, and mounting them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from moc.errors import ConfigError, NoGraspError
from moc.model import DepthData, GraspData, GraspProposal, ObjectModel
from moc.perception.grasp_quality import grasp_quality
from moc.perception.grasps import (
    GraspConfig,
    ObjectFrame,
    edge_filled,
    finger_clearance_m,
    fitting_proposals,
    object_cells,
    object_frame,
    top_height_m,
)
from moc.robot import Operator, Robot
from moc.tasks.pick import PickConfig
from moc.types import Fingers

_GraspKey = tuple[bool, bool, int]


def _grasp_key(
    depth: DepthData,
    grasp: GraspProposal,
    fingers: Fingers,
    *,
    roomy: bool,
    centroid_xy_m: tuple[float, float] | None,
    config: PickConfig,
) -> _GraspKey:
    """How a grasp ranks among the fitting ones (lower first): roomy before tight, holding
    (contacts in the friction cone, a chord wider than the closed fingers) before not, a
    shorter lever arm (in lever_arm_step_m steps). Without a centroid (an object the map
    does not resolve) only the room counts."""
    if centroid_xy_m is None:
        return (not roomy, False, 0)
    top = top_height_m(
        depth, grasp, half_span_m=fingers.inner_half_span_m, half_width_m=config.top_half_width_m
    )
    tips_z_m = config.min_grasp_z_m if top is None else top - config.grasp_depth_m
    quality = grasp_quality(
        depth,
        grasp,
        fingers,
        fingertip_z_m=max(config.min_grasp_z_m, tips_z_m),
        centroid_xy_m=centroid_xy_m,
    )
    return (
        not roomy,
        not quality.holds(fingers, friction=config.grasp_friction, min_grip_m=config.min_grip_m),
        math.floor(quality.lever_arm_m / config.lever_arm_step_m),
    )


def _clears(
    depth: DepthData, grasp: GraspProposal, fingers: Fingers, cfg: PickConfig, *, margin_m: float
) -> bool:
    """Whether both open fingers, their footprints widened by margin_m, reach down beside
    the object (finger_clearance_m at least min_finger_clearance_m)."""
    clearance = finger_clearance_m(
        depth,
        grasp,
        fingers,
        grasp_depth_m=cfg.grasp_depth_m,
        min_grasp_z_m=cfg.min_grasp_z_m,
        margin_m=margin_m,
    )
    return clearance is not None and clearance >= cfg.min_finger_clearance_m


def _ranked(
    depth: DepthData,
    fingers: Fingers,
    proposals: list[GraspProposal],
    centroid_xy_m: tuple[float, float] | None,
    cfg: PickConfig,
) -> list[tuple[_GraspKey, GraspProposal]]:
    """The fitting proposals of one finger setting with their keys, best first (stable:
    equal keys keep the filter's score order)."""
    keyed: list[tuple[_GraspKey, GraspProposal]] = []
    for grasp in proposals:
        # A wider margin only grows the fingers' footprints: the roomy grasps are those of
        # the fitting ones that still clear the object with it.
        roomy = _clears(depth, grasp, fingers, cfg, margin_m=cfg.comfort_margin_m)
        keyed.append(
            (
                _grasp_key(
                    depth, grasp, fingers, roomy=roomy, centroid_xy_m=centroid_xy_m, config=cfg
                ),
                grasp,
            )
        )
    return sorted(keyed, key=lambda k: k[0])


# A solid block: this share of its patch's cells stands at least _SOLID_LEVEL of its top
# high, and the patch is _SOLID_CELLS_ACROSS cells across. Lab maps (dev scans): boxes and
# cans 0.93-1.0, a plate 0.36-0.43 (a rim round a low middle).
_SOLID_SHARE = 0.8
_SOLID_LEVEL = 0.6
_SOLID_CELLS_ACROSS = 3
_SOLID_MIN_TOP_M = 0.02  # lower, a slab is grasped at the table (a cell or two of it)


def _resolved(depth: DepthData, cfg: PickConfig) -> bool:
    """Whether the map resolves the object's section at the fingertips' height: its top
    (the highest cell of the largest raised patch; one spike on the table is not it) at
    least grasp_depth_m + min_grasp_z_m + min_body_m up, or a solid block lower than that.

    A gelatin box lying flat is 3 cm tall, a plate 2.7 cm: by height alone the box was
    "flat" and its grasps kept the filter's order, a corner first (3 of 3 slipped on a dev
    robot). A block's section is its whole solid patch; a plate's is not (its rim overhangs
    a narrower foot), nor a utensil's (a cell or two of noise).
    """
    min_height_m = GraspConfig().min_object_height_m
    cells = object_cells(depth.heightmap_m, min_height_m)
    if not cells.any():
        return False
    heights = edge_filled(depth.heightmap_m, min_height_m)[cells]
    top = float(heights.max())
    if top >= cfg.grasp_depth_m + cfg.min_grasp_z_m + cfg.min_body_m:
        return True
    rows, cols = np.nonzero(cells)
    across = min(int(np.ptp(rows)), int(np.ptp(cols))) + 1
    solid = float(np.mean(heights >= _SOLID_LEVEL * top))
    return top >= _SOLID_MIN_TOP_M and across >= _SOLID_CELLS_ACROSS and solid >= _SOLID_SHARE


def _axis_grasps(
    depth: DepthData, fingers: Fingers, frame: ObjectFrame, score: float, cfg: PickConfig
) -> list[GraspProposal]:
    """Grasps at the object's centroid closing along each of its axes, those whose fingers
    reach down beside it (with the best filter score of these fingers, score).

    The filters close at 0, 45, 90 or 135° on a 1 cm grid: a box at 52° is closed 7° off its
    sides, where its fingers fit only at its corners (a pudding box, 5 of 5 missed).
    """
    grasps = []
    for axis in (frame.major_axis_rad, frame.major_axis_rad + math.pi / 2.0):
        grasp = GraspProposal(
            x_m=frame.centre_xy_m[0],
            y_m=frame.centre_xy_m[1],
            theta_rad=float(axis % math.pi),
            score=score,
            prior_successes=score,
            prior_failures=1.0 - score,
            finger_gap_m=fingers.gap_m,
        )
        if _clears(depth, grasp, fingers, cfg, margin_m=cfg.finger_margin_m):
            grasps.append(grasp)
    return grasps


def fit_fingers(
    depth: DepthData, options: Mapping[str, Fingers], *, config: PickConfig | None = None
) -> list[tuple[str, list[GraspProposal]]]:
    """The finger settings that fit around the object, best first, each with its grasps
    whose open fingers reach down beside the object (fitting_proposals), best first.

    A grasp ranks by: whether it fits with comfort_margin_m of room beside each finger
    (localization is good to a few millimetres); whether it holds: its contacts lie in the
    friction cone and its chord is wider than the closed fingers (moc.perception.grasp_quality:
    the filter's best score is often a can's rim or a box's corner, which squeeze out of the
    fingers); its lever arm about the object's
    centroid (objects taller than the grasp's depth, see below); then the filter's
    score. A setting ranks by its best grasp, then the
    narrowest-closing first, because thin parts (a handle, a rim) need fingers that close
    far. Settings with no fitting grasp are left out; NoGraspError naming every option when
    none fits.
    """
    cfg = config or PickConfig()
    if not options:
        raise ConfigError("fit_fingers needs at least one finger setting")
    # A flat object (a fork, a plate) is grasped at min_grasp_z_m, where its section is a
    # cell or two of the map, noise included (or a plate's rim, not what the fingers meet):
    # contacts and chords read there would be the interpolation's, so the filter's order
    # stands. Taller objects and solid blocks are taken through their body (_resolved).
    resolved = _resolved(depth, cfg)
    frame = object_frame(depth) if resolved else None
    centroid_xy_m = None if frame is None else frame.centre_xy_m
    fitted: list[tuple[_GraspKey, float, str, list[GraspProposal]]] = []
    for name, fingers in options.items():
        proposals = fitting_proposals(
            depth,
            fingers,
            grasp_depth_m=cfg.grasp_depth_m,
            min_grasp_z_m=cfg.min_grasp_z_m,
            min_clearance_m=cfg.min_finger_clearance_m,
            margin_m=cfg.finger_margin_m,
        )
        if not proposals:
            continue
        if frame is not None:
            # After the filter's own: equal keys keep the filter's grasp.
            proposals += _axis_grasps(depth, fingers, frame, proposals[0].score, cfg)
        ranked = _ranked(depth, fingers, proposals, centroid_xy_m, cfg)
        fitted.append((ranked[0][0], fingers.closed_gap_m, name, [g for _, g in ranked]))
    if not fitted:
        widths = ", ".join(f"{n} (opens {f.open_gap_m * 100:.1f} cm)" for n, f in options.items())
        raise NoGraspError(f"no finger setting fits around the object: tried {widths}")
    return [(name, grasps) for _, _, name, grasps in sorted(fitted, key=lambda f: f[:2])]


def fit_grasps(robot: Robot, model: ObjectModel) -> ObjectModel:
    """The model with grasps for the robot's finger slots.

    A fresh scan's proposals (no attempts yet, made for no fingers in particular) are
    replaced by those whose open fingers reach down beside the object, for every slot where
    any do, best slot first (fit_fingers). A model with attempts, or
    whose proposals already name their fingers, is returned as it is: its experiences stay
    valid. NoGraspError when the object is too wide for every slot.
    """
    grasps = model.grasps
    if model.depth is None or grasps.attempts or any(p.finger_gap_m for p in grasps.proposals):
        return model
    fitted = fit_fingers(model.depth, robot.finger_slots)
    proposals = tuple(p for _, group in fitted for p in group)
    return dataclasses.replace(model, grasps=GraspData(proposals=proposals))


def finger_groups(model: ObjectModel) -> list[tuple[tuple[float, float] | None, list[int]]]:
    """The model's proposal indices grouped by the fingers they are for, in the order the
    model lists them (fit_grasps lists the best-fitting fingers first)."""
    groups: dict[tuple[float, float] | None, list[int]] = {}
    for index, proposal in enumerate(model.grasps.proposals):
        groups.setdefault(proposal.finger_gap_m, []).append(index)
    return list(groups.items())


def slot_for_gap(robot: Robot, gap_m: tuple[float, float] | None) -> str:
    """The slot whose fingers have this (closed, open) gap; None is the innermost slot."""
    options = robot.finger_slots
    if gap_m is None:
        return next(iter(options))
    for slot, fingers in options.items():
        if (
            abs(fingers.closed_gap_m - gap_m[0]) < 5e-4
            and abs(fingers.open_gap_m - gap_m[1]) < 5e-4
        ):
            return slot
    listed = ", ".join(
        f"{s} ({f.closed_gap_m * 1000:.0f}-{f.open_gap_m * 1000:.0f} mm)"
        for s, f in options.items()
    )
    raise ConfigError(
        f"no finger slot gives a {gap_m[0] * 1000:.0f}-{gap_m[1] * 1000:.0f} mm gap; "
        f"this gripper's slots: {listed}"
    )


def mount_fingers(robot: Robot, operator: Operator, gap_m: tuple[float, float] | None) -> None:
    """Have the operator move the fingers to the slot with this gap (if not there already)."""
    operator.change_fingers(slot_for_gap(robot, gap_m))


def pick_config(robot: Robot) -> PickConfig:
    """PickConfig for the fingers the robot has mounted now."""
    return PickConfig(fingers=robot.fingers)
