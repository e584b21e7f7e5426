"""The NCC localizer: where is a scanned object now, as (x, y, θ) of its registered frame?

Mean-subtracted, L2-normalised cross-correlation (cv2.matchTemplate, TM_CCOEFF_NORMED) of the
template whose height is closest to the current camera height against the current image,
resampled so one image pixel covers the template's metres per pixel at the table. Rotated
templates are scored only inside their inscribed circle (a matchTemplate mask; "square"
support cuts them to the square inside it instead), so no interpolated corner takes part.
Template pixels that the current image still shows unchanged at their scan-time place on the
table are table texture, which does not move with the object; they are masked out too
(`suppress_static`), otherwise a template with much table in it would "find" the object
where it was at scan time. The search is coarse to fine: all rotations at half resolution
over the whole image, the best few candidates refined in rotation (a shrinking bracket) and
scale (3 scales, step 1.02) at full resolution in a small window, then a parabolic sub-pixel
fit of the correlation peak in x, y and rotation. When turns more than 10° apart score
within tie_margin of each other, the tie is broken on what tells them apart (turns.py).

The frames involved are described in frames.py; yaw modulo a template's rotational symmetry
in symmetry.py.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import DataError, LocalizationError
from moc.geometry import Pose
from moc.model import CONTINUOUS_SYMMETRY, RegistrationCrop
from moc.perception.registration.config import RegistrationConfig
from moc.perception.registration.frames import (
    axis_yaw,
    check_positive,
    pixel_ray_table,
    planar_pose,
)
from moc.perception.registration.match import (
    Candidate,
    parabola_offset,
    peak_offset,
    rotated,
    support_side,
)
from moc.perception.registration.prepare import (
    circle_mask,
    filled_rgb,
    moving_weights,
    object_weights,
    prepare,
    prepare_colour,
)
from moc.perception.registration.prior import SearchPrior, search_window
from moc.perception.registration.turns import turn_sweep, wedge_score
from moc.types import Image

# A match near a candidate: (score, x, y, response, argmax in the response, template side).
_Scored = tuple[float, float, float, NDArray[np.float32], tuple[int, int], int]


@dataclass(frozen=True, kw_only=True)
class Registration:
    """Where a registered object is now: its registered frame's pose (x, y, θ) in the table.

    offset_px is where the template centre was found in the image, relative to the
    principal point (u right, v down, full-resolution image pixels); rotation_rad is the
    template's rotation in the image (from +u towards +v), reduced modulo the template's
    symmetry to the turn nearest zero (0 for continuous symmetry); scale the magnification
    ratio found. theta_rad is the registered x axis's yaw modulo 2π/symmetry_order, or None
    when the template is continuously symmetric (yaw undefined); raw_theta_rad is the yaw
    of the best match ignoring symmetry (for diagnostics only: with symmetry it is one of
    several equally good answers).
    """

    x_m: float
    y_m: float
    theta_rad: float | None
    table_z_m: float
    score: float
    template_index: int
    offset_px: tuple[float, float]
    rotation_rad: float
    scale: float
    symmetry_order: int = 1  # the template's RegistrationCrop.rotational_symmetry
    raw_theta_rad: float = 0.0
    camera_yaw_rad: float = 0.0  # yaw of the image's x axis on the table

    @property
    def yaw_defined(self) -> bool:
        """False for a continuously symmetric template: any yaw is equally right."""
        return self.theta_rad is not None

    def table_T_object(self, *, yaw_if_undefined_rad: float | None = None) -> Pose:
        """The registered frame's current pose in the table frame.

        For a continuously symmetric template the yaw is undefined: pass the yaw to use
        (any is equally right, e.g. the current camera's, camera_yaw_rad) or get a
        LocalizationError.
        """
        theta = self.theta_rad
        if theta is None:
            if yaw_if_undefined_rad is None:
                raise LocalizationError(
                    "the template is continuously symmetric, so its yaw is undefined; "
                    "pass yaw_if_undefined_rad to choose one"
                )
            theta = yaw_if_undefined_rad
        return planar_pose(self.x_m, self.y_m, self.table_z_m, theta)


class Localizer:
    """Finds a registered object in a camera image by rotation- and scale-searched NCC."""

    def __init__(self, config: RegistrationConfig | None = None) -> None:
        """A localizer with the given settings (defaults: RegistrationConfig())."""
        self.config = config or RegistrationConfig()
        # The template's weights (1 counts, 0 is static table) for the current locate call,
        # at the resolution of the template being matched; None: every pixel counts.
        self._weights: NDArray[np.float32] | None = None

    def choose_template(self, templates: Sequence[RegistrationCrop], height_m: float) -> int:
        """Index of the template whose height is closest to height_m."""
        if not templates:
            raise DataError("no registration templates given: the model has none")
        return int(np.argmin([abs(t.height_m - height_m) for t in templates]))

    def locate(
        self,
        image: Image,
        templates: Sequence[RegistrationCrop],
        *,
        table_z_m: float = 0.0,
        min_score: float | None = None,
        prior: SearchPrior | None = None,
        object_masks: Sequence[NDArray[np.float32] | None] | None = None,
    ) -> Registration:
        """The registered frame's current pose, from the template of the closest height.

        With a prior (a tracker's), only matches near it are searched (registration.prior);
        object_masks (one per template, registration.footprint) say which template pixels
        are the object, else the template's own proposals do. LocalizationError when the
        best correlation is below min_score (default config.min_score): not in view.
        """
        cfg = self.config
        threshold = cfg.min_score if min_score is None else min_score
        cam = image.table_T_camera
        height_m = float(cam.position_m[2]) - table_z_m
        check_positive(height_m, "camera height above the table")
        index = self.choose_template(templates, height_m)
        crop = templates[index]
        # Resample the image so one pixel covers the template's metres per pixel at the table.
        image_m_per_px = height_m / image.intrinsics.fx_px
        factor = image_m_per_px / crop.m_per_px
        work_rgb = cv2.resize(image.rgb, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA)
        work_rgb = np.asarray(work_rgb, dtype=np.uint8)
        if image.valid_mask is not None:
            # Filled before the matching image is made: its high-pass would spread a
            # finger's edge into the seen pixels beside it.
            work_rgb = filled_rgb(work_rgb, image.valid_mask, cfg.unseen_fill_sigma_px)
        work = prepare(work_rgb, cfg.channels, cfg.blur_sigma_px)
        tpl = prepare(crop.rgb, cfg.channels, cfg.blur_sigma_px)
        if tpl.shape[0] != tpl.shape[1]:
            raise DataError(f"registration templates must be square, got {tpl.shape[:2]}")
        self._weights = None
        if cfg.suppress_static:
            own = object_masks[index] if object_masks is not None else object_weights(crop)
            self._weights = self._static_weights(image, crop, table_z_m, own)
        work_shape = work_rgb.shape
        x0 = y0 = 0
        if prior is not None:
            x0, y0, x1, y1 = search_window(
                image, work_shape, prior, table_z_m, crop.m_per_px, tpl.shape[0]
            )
            work, work_rgb = work[y0:y1, x0:x1], work_rgb[y0:y1, x0:x1]
        best = self._search(work, tpl, work_rgb, crop)
        best = dataclasses.replace(best, x_px=best.x_px + x0, y_px=best.y_px + y0)
        if best.score < threshold:
            raise LocalizationError(
                f"object not found: best registration score {best.score:.3f} is below "
                f"min_score {threshold} (template {index}, height {crop.height_m:.3f} m); "
                "is the object in the camera's view?"
            )
        return _registration(image, work_shape[:2], best, index, crop, table_z_m)

    def _static_weights(
        self,
        image: Image,
        crop: RegistrationCrop,
        table_z_m: float,
        own: NDArray[np.float32] | None,
    ) -> NDArray[np.float32] | None:
        """The template's weights with static table masked out, or None to use every pixel."""
        # Only the object's own pixels (where the template shows it) that changed: the
        # table around it, unchanged or out of view now, would otherwise let a template
        # that is mostly table find the same table texture somewhere else.
        moving = moving_weights(image, crop, table_z_m, self.config)
        if moving is not None and own is not None:
            both = moving * own
            return both if float(both.mean()) >= 0.03 else own
        return moving if moving is not None else own

    def _search(
        self,
        work: NDArray[np.float32],
        tpl: NDArray[np.float32],
        work_rgb: NDArray[np.uint8],
        crop: RegistrationCrop,
    ) -> Candidate:
        """The template's best pose in the working image (config.search), near-ties broken."""
        cfg = self.config
        if cfg.search == "exhaustive":
            return self._exhaustive(work, tpl)
        refined = [self._refine(work, tpl, cand)[0] for cand in self._coarse(work, tpl)]
        best = max(refined, key=lambda cand: cand.score)
        # A symmetric template's near-tie turns are equally right: nothing to break.
        if cfg.tie_margin > 0 and crop.rotational_symmetry == 1:
            colour_rgb = None
            if cfg.tie_criterion in ("colour", "residual"):
                colour_rgb = (work_rgb, crop.rgb)
            best = self._break_tie(work, tpl, refined, best, colour_rgb)
        return best

    def _match(
        self, image: NDArray[np.float32], template: NDArray[np.float32], angle: float, scale: float
    ) -> tuple[NDArray[np.float32], int]:
        """NCC response of the template turned and scaled over image, and its support's side."""
        support = self.config.support
        tpl = rotated(template, angle, scale, support)
        side = tpl.shape[0]
        if image.shape[0] < side or image.shape[1] < side:
            return np.full((1, 1), -1.0, dtype=np.float32), side
        if self._weights is not None:
            weights = rotated(self._weights, angle, scale, support)
            mask = np.where(weights > 0.5, circle_mask(side), 0).astype(np.uint8)
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED, mask=mask)
            res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        elif support == "circle":
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED, mask=circle_mask(side))
            # Flat (zero-variance) windows give inf/NaN under a mask: they match nothing.
            res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        else:
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED)
        return np.asarray(res, dtype=np.float32), side

    def _coarse(self, image: NDArray[np.float32], template: NDArray[np.float32]) -> list[Candidate]:
        """The coarse stage: every coarse rotation at half resolution, the best few kept."""
        small_img = np.asarray(cv2.pyrDown(image), dtype=np.float32)
        small_tpl = np.asarray(cv2.pyrDown(template), dtype=np.float32)
        full_weights = self._weights
        if full_weights is not None:
            self._weights = np.asarray(
                cv2.resize(full_weights, small_tpl.shape[1::-1], interpolation=cv2.INTER_AREA),
                dtype=np.float32,
            )
        try:
            results = self._coarse_scan(small_img, small_tpl)
        finally:
            self._weights = full_weights
        return self._pick_candidates(results)

    def _coarse_scan(
        self, small_img: NDArray[np.float32], small_tpl: NDArray[np.float32]
    ) -> list[Candidate]:
        """The best match of each coarse rotation, in working (full-resolution) pixels."""
        cfg = self.config
        results: list[Candidate] = []
        for k in range(cfg.coarse_rotations):
            angle = 2.0 * math.pi * k / cfg.coarse_rotations
            res, side = self._match(small_img, small_tpl, angle, 1.0)
            _, best, _, loc = cv2.minMaxLoc(res)
            c = (side - 1) / 2.0
            # pyrDown halves: working pixel x maps to small pixel (x - 0.5) / 2.
            results.append(
                Candidate(
                    score=float(best),
                    x_px=2.0 * (loc[0] + c) + 0.5,
                    y_px=2.0 * (loc[1] + c) + 0.5,
                    angle_rad=angle,
                    scale=1.0,
                )
            )
        return results

    def _pick_candidates(self, results: list[Candidate]) -> list[Candidate]:
        """The best coarse results that differ in rotation or position, to be refined."""
        cfg = self.config
        results = sorted(results, key=lambda cand: -cand.score)
        chosen: list[Candidate] = []
        min_sep = 2.0 * math.pi / cfg.coarse_rotations * 1.5
        # Beyond cfg.candidates, more only while they score nearly as well as the best: a
        # near-symmetric view (a ring with a small handle) needs its true turn among them.
        limit = max(cfg.candidates, cfg.tie_candidates if cfg.tie_margin > 0 else 0)
        for cand in results:
            if len(chosen) >= cfg.candidates and cand.score < results[0].score - cfg.tie_margin:
                break
            if all(
                abs(math.remainder(cand.angle_rad - other.angle_rad, 2 * math.pi)) > min_sep
                or math.hypot(cand.x_px - other.x_px, cand.y_px - other.y_px) > 8
                for other in chosen
            ):
                chosen.append(cand)
            if len(chosen) == limit:
                break
        return chosen

    def _break_tie(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        refined: list[Candidate],
        best: Candidate,
        colour_rgb: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None,
    ) -> Candidate:
        """The best of the refined candidates at other turns scoring within tie_margin of best.

        By tie_criterion: the residual sweep's turn (see _sweep_tie), the best match on the
        colour images after refining each there (_colour_tie), or, without colour_rgb (the
        working image's and the template's RGB), the one whose worst wedge matches best
        (turns.wedge_score): the whole-disc NCC of a near-symmetric view hardly sees
        the detail that tells its turns apart, and the shading, which follows the light and
        not the object, can favour a wrong turn.
        """
        cfg = self.config
        rivals = [
            cand
            for cand in refined
            if cand is not best
            and cand.score >= best.score - cfg.tie_margin
            and abs(math.remainder(cand.angle_rad - best.angle_rad, 2 * math.pi))
            > math.radians(cfg.tie_min_turn_deg)
        ]
        if not rivals:
            return best
        if cfg.tie_criterion == "residual" and colour_rgb is not None:
            return self._sweep_tie(image, template, best, colour_rgb)
        if colour_rgb is not None:
            return self._colour_tie(image, template, [best, *rivals], colour_rgb)
        scored = [
            (wedge_score(image, template, cand, self._weights, cfg.tie_wedges), cand)
            for cand in [best, *rivals]
        ]
        return max(scored, key=lambda item: item[0])[1]

    def _sweep_tie(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        best: Candidate,
        colour_rgb: tuple[NDArray[np.uint8], NDArray[np.uint8]],
    ) -> Candidate:
        """The residual criterion: best if the sweep's turn agrees, else the sweep's turn."""
        cfg = self.config
        sweep_look = {
            "highpass_sigma_px": cfg.sweep_highpass_sigma_px,
            "chroma_weight": cfg.sweep_chroma_weight,
        }
        img_c = prepare_colour(colour_rgb[0], cfg, **sweep_look)
        tpl_c = prepare_colour(colour_rgb[1], cfg, **sweep_look)
        angle, x, y = turn_sweep(img_c, tpl_c, best, self._weights, cfg)
        if abs(math.remainder(angle - best.angle_rad, 2 * math.pi)) <= math.radians(
            cfg.sweep_agree_deg
        ):
            return best  # the matching image's turn agrees, and is the finer of the two
        # Otherwise the sweep's turn stands, and the matching image only places the object
        # at it: refined in turn too, its optimum slides back towards where the
        # light falls as it did at scan time (degrees, on a tall shiny bottle).
        swept = Candidate(score=-2.0, x_px=x, y_px=y, angle_rad=angle, scale=best.scale)
        placed = self._refine_position(image, template, swept)
        return placed if placed.score >= cfg.min_score else best

    def _colour_tie(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        turns: list[Candidate],
        colour_rgb: tuple[NDArray[np.uint8], NDArray[np.uint8]],
    ) -> Candidate:
        """The colour criterion: the turn that matches best on the colour images."""
        cfg = self.config
        img_c = prepare_colour(colour_rgb[0], cfg)
        tpl_c = prepare_colour(colour_rgb[1], cfg)
        # Each turn is refined again on the colour image: the matching image's optimum of a wrong
        # turn's neighbourhood may sit degrees away from where the colour agrees best.
        refine = self._refine if cfg.colour_full_refine else self._refine_turn
        again = [refine(img_c, tpl_c, cand)[0] for cand in turns]
        pick = max(again, key=lambda cand: cand.score)
        # Keep the matching image's score (what min_score is set against) at the pose.
        score = self._score_at(image, template, pick, pick.angle_rad, pick.scale)[0]
        return dataclasses.replace(pick, score=score)

    def _exhaustive(self, image: NDArray[np.float32], template: NDArray[np.float32]) -> Candidate:
        """Every rotation × scale over the whole image (the reference's search; a baseline)."""
        cfg = self.config
        half_steps = (cfg.scales - 1) // 2
        best: tuple[float, float, float, float, float, NDArray[np.float32], tuple[int, int]]
        best = (-2.0, 0.0, 0.0, 0.0, 1.0, np.zeros((1, 1), np.float32), (0, 0))
        for k in range(cfg.coarse_rotations):
            angle = 2.0 * math.pi * k / cfg.coarse_rotations
            for j in range(-half_steps, half_steps + 1):
                scale = cfg.scale_step**j
                res, side = self._match(image, template, angle, scale)
                _, score, _, loc = cv2.minMaxLoc(res)
                if score > best[0]:
                    c = (side - 1) / 2.0
                    best = (
                        float(score),
                        loc[0] + c,
                        loc[1] + c,
                        angle,
                        scale,
                        res,
                        (loc[0], loc[1]),
                    )
        score, x, y, angle, scale, res, (ix, iy) = best
        if cfg.subpixel:
            dx, dy = peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return Candidate(score=score, x_px=x, y_px=y, angle_rad=angle, scale=scale)

    def _score_at(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        cand: Candidate,
        angle: float,
        scale: float,
    ) -> _Scored:
        """Best score near cand for (angle, scale): (score, x, y, response, argmax, side)."""
        w = self.config.fine_window_px
        side = support_side(template.shape[0], scale, self.config.support)
        half = (side - 1) // 2
        h_img, w_img = image.shape[:2]
        cx, cy = round(cand.x_px), round(cand.y_px)
        x0 = max(0, cx - half - w)
        y0 = max(0, cy - half - w)
        x1 = min(w_img, cx + half + w + 1)
        y1 = min(h_img, cy + half + w + 1)
        roi = image[y0:y1, x0:x1]
        res, side = self._match(roi, template, angle, scale)
        _, best, _, loc = cv2.minMaxLoc(res)
        c = (side - 1) / 2.0
        return float(best), x0 + loc[0] + c, y0 + loc[1] + c, res, (loc[0], loc[1]), side

    def _refine(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: Candidate
    ) -> tuple[Candidate, float]:
        """Refine one coarse candidate in rotation, scale and sub-pixel position."""
        best, angle = self._refine_rotation(image, template, cand)
        # Scale at the refined angle; then the sub-pixel peak at the best scale.
        final, best_scale = self._best_scale(image, template, best, angle)
        score, x, y, res, (ix, iy), _ = final
        dx, dy = peak_offset(res, ix, iy) if self.config.subpixel else (0.0, 0.0)
        refined = Candidate(
            score=score, x_px=x + dx, y_px=y + dy, angle_rad=angle, scale=best_scale
        )
        return refined, score

    def _refine_rotation(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: Candidate
    ) -> tuple[Candidate, float]:
        """cand's rotation refined at the nominal scale: (best match, its refined angle).

        The best match of a shrinking bracket of rotations; its angle is refined by a
        parabola through the last bracket when config.subpixel.
        """
        cfg = self.config
        best = cand
        best_score = -2.0
        step = math.radians(360.0 / cfg.coarse_rotations) / 2.0
        fine = math.radians(cfg.fine_rotation_step_deg)
        angle = cand.angle_rad
        # Rotation: a shrinking bracket around the current best angle, at the nominal scale.
        evaluated: dict[float, float] = {}
        for _ in range(cfg.fine_rounds + 1):
            for k in (-1, 0, 1):
                a = angle + k * step
                key = round(a, 9)
                if key not in evaluated:
                    s, x, y, _, _, _ = self._score_at(image, template, best, a, 1.0)
                    evaluated[key] = s
                    if s > best_score:
                        best_score = s
                        best = Candidate(score=s, x_px=x, y_px=y, angle_rad=a, scale=1.0)
            angle = best.angle_rad
            if step <= fine:
                break
            step = max(step / 2.0, fine)
        # Parabolic refinement of the angle from the last bracket.
        left = evaluated.get(round(angle - step, 9))
        right = evaluated.get(round(angle + step, 9))
        if left is None:
            left = self._score_at(image, template, best, angle - step, 1.0)[0]
        if right is None:
            right = self._score_at(image, template, best, angle + step, 1.0)[0]
        if cfg.subpixel:
            return best, angle + step * parabola_offset(left, best_score, right)
        return best, angle

    def _best_scale(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        cand: Candidate,
        angle: float,
    ) -> tuple[_Scored, float]:
        """The best of config.scales scales near cand at angle: (its match, the scale).

        Of equal scores the first tried wins (scale_step ** -half first).
        """
        cfg = self.config
        half_steps = (cfg.scales - 1) // 2
        scales = [cfg.scale_step**k for k in range(-half_steps, half_steps + 1)]
        best_scale = 1.0
        final: _Scored | None = None
        for sc in scales:
            result = self._score_at(image, template, cand, angle, sc)
            if final is None or result[0] > final[0]:
                final = result
                best_scale = sc
        assert final is not None
        return final, best_scale

    def _refine_position(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: Candidate
    ) -> Candidate:
        """cand's best (sub-pixel) position at its own turn and scale."""
        score, x, y, res, (ix, iy), _ = self._score_at(
            image, template, cand, cand.angle_rad, cand.scale
        )
        if self.config.subpixel:
            dx, dy = peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return dataclasses.replace(cand, score=score, x_px=x, y_px=y)

    def _refine_turn(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: Candidate
    ) -> tuple[Candidate, float]:
        """A cheaper _refine: rotations cand ± k fine steps (k <= colour_turn_steps) at
        cand's scale, then the parabolic sub-step angle and sub-pixel peak."""
        cfg = self.config
        step = math.radians(cfg.fine_rotation_step_deg)
        ks = range(-cfg.colour_turn_steps, cfg.colour_turn_steps + 1)
        results = [
            self._score_at(image, template, cand, cand.angle_rad + k * step, cand.scale) for k in ks
        ]
        i = max(range(len(results)), key=lambda j: results[j][0])
        score, x, y, res, (ix, iy), _ = results[i]
        angle = cand.angle_rad + (i - cfg.colour_turn_steps) * step
        if cfg.subpixel and 0 < i < len(results) - 1:
            angle += step * parabola_offset(results[i - 1][0], score, results[i + 1][0])
        if cfg.subpixel:
            dx, dy = peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return Candidate(score=score, x_px=x, y_px=y, angle_rad=angle, scale=cand.scale), score


def _registration(
    image: Image,
    work_shape: tuple[int, ...],
    best: Candidate,
    index: int,
    crop: RegistrationCrop,
    table_z_m: float,
) -> Registration:
    """The Registration of the best match in the working image (of shape work_shape)."""
    cam = image.table_T_camera
    intr = image.intrinsics
    # Working pixel -> full-resolution pixel (cv2.resize maps pixel centres this way).
    sx = work_shape[1] / image.rgb.shape[1]
    sy = work_shape[0] / image.rgb.shape[0]
    u_px = (best.x_px + 0.5) / sx - 0.5
    v_px = (best.y_px + 0.5) / sy - 0.5
    point = pixel_ray_table(cam, intr, u_px, v_px, table_z_m)
    raw_theta = axis_yaw(cam, math.cos(best.angle_rad), math.sin(best.angle_rad))
    order = crop.rotational_symmetry
    theta: float | None
    if order == CONTINUOUS_SYMMETRY:
        rotation, theta = 0.0, None
    else:
        # Of the n equally good turns, the one nearest the camera's own x axis.
        rotation = math.remainder(best.angle_rad, 2 * math.pi / order)
        theta = axis_yaw(cam, math.cos(rotation), math.sin(rotation))
    return Registration(
        x_m=float(point[0]),
        y_m=float(point[1]),
        theta_rad=theta,
        table_z_m=table_z_m,
        score=best.score,
        template_index=index,
        offset_px=(u_px - intr.cx_px, v_px - intr.cy_px),
        rotation_rad=rotation,
        scale=best.scale,
        symmetry_order=order,
        raw_theta_rad=raw_theta,
        camera_yaw_rad=axis_yaw(cam, 1.0, 0.0),
    )
