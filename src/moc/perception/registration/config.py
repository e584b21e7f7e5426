"""Settings of the NCC localizer: RegistrationConfig and the modes it chooses between."""

from __future__ import annotations

from dataclasses import dataclass

from moc.errors import ConfigError
from moc.perception.registration.frames import check_positive

CHANNEL_MODES: tuple[str, ...] = ("gray", "rgb", "shading")
# "coarse_to_fine": all rotations at half resolution, the best few refined at full
# resolution; "exhaustive": every rotation × scale over the whole full-resolution image
# (the reference's 37 × 3 grid; a baseline, ~10x slower).
SEARCH_MODES: tuple[str, ...] = ("coarse_to_fine", "exhaustive")
# How rotated templates avoid their interpolated corners: "circle" masks the score to the
# inscribed circle (more of the template counts, ~3x slower), "square" cuts the template
# to the square inside that circle.
SUPPORT_MODES: tuple[str, ...] = ("circle", "square")
# How near-ties between turns are re-ranked: "wedge" by the worst wedge's grey NCC,
# "colour" by the whole disc's NCC on a shading-insensitive colour image (high-passed
# lightness plus weighted Lab chroma, see prepare.prepare_colour); "residual" by a sweep of
# every turn on what the template has beyond its rotational average (see turns.turn_sweep).
TIE_CRITERIA: tuple[str, ...] = ("residual", "wedge", "colour")


@dataclass(frozen=True, kw_only=True)
class RegistrationConfig:
    """Settings of the NCC localizer (defaults measured by benchmarks/localization.py)."""

    # Coarse rotations over the full turn (the reference searched 37 rotations).
    coarse_rotations: int = 36
    # Candidates (distinct rotations) carried from the coarse to the fine stage.
    candidates: int = 3
    # Fine rotation refinement: steps around each candidate (±span, then ±span/4 ...).
    fine_rotation_step_deg: float = 2.5
    fine_rounds: int = 3
    # Scales searched around the nominal magnification (the reference: 3 scales, step 1.02).
    scales: int = 3
    scale_step: float = 1.02
    # Half-size of the full-resolution search window around a coarse peak, template pixels.
    fine_window_px: int = 6
    # Below this best score the object is declared absent.
    min_score: float = 0.45
    # "shading" (prepare.prepare): a lab's light moves, dims and throws the arm's shadow over
    # the object between scan and servo; the grey level follows it, the shading mode not.
    channels: str = "shading"
    support: str = "circle"
    search: str = "coarse_to_fine"
    # Parabolic sub-pixel (and sub-step rotation) refinement of the correlation peak.
    subpixel: bool = True
    # Drop template pixels that still look the same in the current image at their scan-time
    # place on the table: that is table texture, which does not move with the object.
    suppress_static: bool = True
    static_diff_threshold: float = 18.0  # grey levels
    # Blur (sigma, template pixels) applied to both images before matching.
    blur_sigma_px: float = 0.7
    # Unseen pixels of the image (Image.valid_mask: the robot's fingers, the lens's empty
    # corners) are filled with the mean of the seen ones this far around (prepare.fill_unseen).
    unseen_fill_sigma_px: float = 6.0
    # Near-ties between turns (asymmetric templates only): candidates whose score is within
    # tie_margin of the best, at least tie_min_turn_deg away, are re-ranked by tie_criterion
    # (TIE_CRITERIA; "wedge" uses tie_wedges wedges); up to tie_candidates coarse turns are
    # refined for it. tie_margin = 0 turns this off.
    tie_margin: float = 0.08
    tie_candidates: int = 8
    tie_min_turn_deg: float = 10.0
    tie_wedges: int = 24
    tie_criterion: str = "residual"
    # The residual sweep: turns sampled over the full circle, and the largest offset
    # (template pixels) searched for the centre the template is most symmetric about.
    sweep_turns: int = 360
    sweep_centre_search_px: int = 25
    # Within this of the sweep's turn the grey NCC's own (finer) turn is kept.
    sweep_agree_deg: float = 3.0
    # The sweep's image: lightness high-passed at this sigma (template pixels) and chroma
    # weighted so (chosen on servo views of mustard, lemon, orange, banana and a mug kept
    # apart from the benchmark's placements: 5 wrong turns of 158, vs 9 with the colour
    # criterion's 3 px / 3x and 30 with the grey NCC alone).
    sweep_highpass_sigma_px: float = 6.0
    sweep_chroma_weight: float = 1.0
    # The colour image of the "colour" criterion: lightness minus its Gaussian blur of this
    # sigma (template pixels; removes the smooth shading that moves with the light, not
    # with the object) and the Lab chroma channels times colour_chroma_weight (the table is
    # nearly grey, so chroma is the object's own).
    colour_highpass_sigma_px: float = 3.0
    colour_chroma_weight: float = 3.0
    # Each near-tie turn is refined on the colour image over ±colour_turn_steps steps of
    # fine_rotation_step_deg at its grey scale (colour_full_refine: the whole
    # Localizer._refine, ~2x slower for the same result on the benchmark's final views).
    colour_turn_steps: int = 2
    colour_full_refine: bool = False

    def __post_init__(self) -> None:
        """Reject settings outside their valid range (ConfigError)."""
        if self.coarse_rotations < 1:
            raise ConfigError(f"coarse_rotations must be >= 1, got {self.coarse_rotations}")
        if self.candidates < 1:
            raise ConfigError(f"candidates must be >= 1, got {self.candidates}")
        if self.fine_rounds < 0:
            raise ConfigError(f"fine_rounds must be >= 0, got {self.fine_rounds}")
        if self.scales < 1 or self.scales % 2 == 0:
            raise ConfigError(f"scales must be an odd number >= 1, got {self.scales}")
        for name in ("fine_rotation_step_deg", "scale_step"):
            check_positive(getattr(self, name), name)
        if self.fine_window_px < 1:
            raise ConfigError(f"fine_window_px must be >= 1, got {self.fine_window_px}")
        if not -1.0 <= self.min_score <= 1.0:
            raise ConfigError(f"min_score must be in [-1, 1], got {self.min_score}")
        if self.channels not in CHANNEL_MODES:
            raise ConfigError(
                f"unknown channels {self.channels!r}; valid: {', '.join(CHANNEL_MODES)}"
            )
        if self.search not in SEARCH_MODES:
            raise ConfigError(f"unknown search {self.search!r}; valid: {', '.join(SEARCH_MODES)}")
        if self.support not in SUPPORT_MODES:
            raise ConfigError(
                f"unknown support {self.support!r}; valid: {', '.join(SUPPORT_MODES)}"
            )
        if not self.unseen_fill_sigma_px > 0:
            raise ConfigError(f"unseen_fill_sigma_px must be > 0, got {self.unseen_fill_sigma_px}")
        if self.blur_sigma_px < 0:
            raise ConfigError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px}")
        if not 0.0 <= self.tie_margin <= 1.0:
            raise ConfigError(f"tie_margin must be in [0, 1], got {self.tie_margin}")
        if self.tie_candidates < 1 or self.tie_wedges < 1:
            raise ConfigError("tie_candidates and tie_wedges must be >= 1")
        if not 0.0 <= self.sweep_agree_deg <= 45.0:
            raise ConfigError(f"sweep_agree_deg must be in [0, 45], got {self.sweep_agree_deg}")
        if self.sweep_turns < 36:
            raise ConfigError(f"sweep_turns must be >= 36, got {self.sweep_turns}")
        if self.sweep_centre_search_px < 0:
            raise ConfigError(
                f"sweep_centre_search_px must be >= 0, got {self.sweep_centre_search_px}"
            )
        if self.colour_turn_steps < 1:
            raise ConfigError(f"colour_turn_steps must be >= 1, got {self.colour_turn_steps}")
        if self.tie_criterion not in TIE_CRITERIA:
            raise ConfigError(
                f"unknown tie_criterion {self.tie_criterion!r}; valid: {', '.join(TIE_CRITERIA)}"
            )
        for name in (
            "colour_highpass_sigma_px",
            "colour_chroma_weight",
            "sweep_highpass_sigma_px",
            "sweep_chroma_weight",
        ):
            check_positive(getattr(self, name), name)
