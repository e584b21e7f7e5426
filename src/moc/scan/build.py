"""Build the object model (moc.model.ObjectModel) from what a scan measured."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from moc.errors import NoObjectError
from moc.model import (
    DepthData,
    DetectorCache,
    GraspData,
    JsonValue,
    ModelMetadata,
    ObjectModel,
    PhaseTime,
)
from moc.perception.detector import Detector
from moc.perception.detector_config import PART_NAMES
from moc.perception.grasps import propose_grasps
from moc.perception.heightmap import accumulate_heightmap
from moc.perception.metric_shape import table_metres_per_px
from moc.scan.data import ScanData


@dataclass(frozen=True, kw_only=True)
class BuildConfig:
    """How the model is built from a scan (defaults: REFERENCE.md)."""

    heightmap_cells: int = 21
    heightmap_cell_m: float = 0.01
    heightmap_fine_cell_m: float = 0.001
    max_grasp_proposals: int | None = None  # None keeps every arm of the searched window


def _tags(object_name: str, kind: str) -> tuple[str, ...]:
    source = object_name.split(":", 1)[0] if ":" in object_name else "object"
    return (source, f"{kind}-scan")


def _depth(data: ScanData, config: BuildConfig) -> DepthData | None:
    if data.kind != "basic" or len(data.raster_points_m) == 0:
        return None
    # The model frame has the table surface at z = 0: heights relative to the calibrated table.
    points = np.asarray(data.raster_points_m, dtype=np.float64).copy()
    points[:, 2] -= data.calibration.table_z_m
    hmap = accumulate_heightmap(
        points,
        centre_xy_m=data.object_xy_m,
        cells=config.heightmap_cells,
        cell_m=config.heightmap_cell_m,
        fine_cell_m=config.heightmap_fine_cell_m,
    )
    return hmap.to_depth_data(points.astype(np.float32))


def _object_top_m(data: ScanData, depth: DepthData | None) -> float | None:
    """The object's top above the table: the scan's first measure (the coarse IR cross), or
    the height map's highest cell when it is higher.

    A lab IR beam drops out or mixes on a mug's thin, steep rim: a quick cross over it can
    miss the rim entirely (a lab mug's top read 2-3 cm, its rim 8 cm) where the raster,
    crossing it on every line, has it; each cell is a median of its readings, so noise
    does not lift it (the single highest readings of a raster stand about 1 cm high).
    """
    first = (
        None if data.object_top_z_m is None else data.object_top_z_m - data.calibration.table_z_m
    )
    if depth is None or not np.isfinite(depth.heightmap_m).any():
        return None if first is None else float(first)
    mapped = float(np.nanmax(depth.heightmap_m))
    return mapped if first is None else float(max(first, mapped))


def _detector_cache(data: ScanData, detector: Detector) -> DetectorCache:
    rows: dict[str, list[np.ndarray]] = {name: [] for name in PART_NAMES}
    for crop in data.crops:
        # Every scan crop was taken at a known table_T_camera: its scale on the table
        # (calibrated surface height) gives the object's size and outline in metres.
        scale = table_metres_per_px(
            crop.table_T_camera, data.intrinsics, crop.bbox_px, table_z_m=data.calibration.table_z_m
        )
        for name, part in detector.describe_parts(crop.rgb, metres_per_px=scale).items():
            rows[name].append(part)
    parts = {name: np.asarray(rows[name], dtype=np.float32) for name in PART_NAMES}
    params: Mapping[str, JsonValue] = dict(detector.cache_params())
    return DetectorCache(arrays={"vectors": detector.combine(parts), **parts}, params=params)


def build_model(
    data: ScanData,
    *,
    name: str | None = None,
    detector: Detector | None = None,
    config: BuildConfig | None = None,
    supersedes: str | None = None,
    extra_attributes: Mapping[str, JsonValue] | None = None,
) -> ObjectModel:
    """The object model of a scan: crops, registration, depth + grasps (basic), detector cache.

    supersedes: the model id of an earlier scan of the same object (the new model is its
    next version); extra_attributes are added to the model's attributes (a job's notes).
    """
    cfg = config or BuildConfig()
    depth = _depth(data, cfg)
    grasps = GraspData()
    if depth is not None:
        try:
            proposals = propose_grasps(depth, max_proposals=cfg.max_grasp_proposals)
        except NoObjectError:
            proposals = []  # nothing stood above the table: a flat object has no crane grasp
        grasps = GraspData(proposals=tuple(proposals))
    cache = _detector_cache(data, detector if detector is not None else Detector())
    cal = data.calibration
    attributes: dict[str, JsonValue] = {
        "object": data.object_name,
        "seed": data.seed,
        "scan_plan": data.plan,
        "scan_xy_m": [float(data.object_xy_m[0]), float(data.object_xy_m[1])],
        "object_radius_m": float(data.object_radius_m),
        "crop_fallbacks": data.crop_fallbacks,
        "calibration": {
            "table_z_m": cal.table_z_m,
            "table_z_camera_m": cal.table_z_camera_m,
            "range_offset_m": cal.range_offset_m,
            "range_xy_offset_m": (
                None if cal.range_xy_offset_m is None else [float(v) for v in cal.range_xy_offset_m]
            ),
            "fx_px": cal.fx_px,
            "created": cal.created,
            "measured_in_this_scan": data.calibrated_now,
        },
    }
    top = _object_top_m(data, depth)
    if top is not None:
        attributes["object_top_z_m"] = top
    attributes.update(extra_attributes or {})
    metadata = ModelMetadata(
        name=name or data.object_name,
        robot=data.robot_id,
        site=data.site,
        scan_kind=data.kind,
        intrinsics=data.intrinsics,
        tags=_tags(data.object_name, data.kind),
        phases=tuple(
            PhaseTime(phase=phase, robot_time_s=t.robot_time_s, human_time_s=t.human_time_s)
            for phase, t in data.phases.items()
        ),
        attributes=attributes,
        supersedes=supersedes,
    )
    return ObjectModel(
        metadata=metadata,
        crops=data.crops,
        registration=data.registration,
        depth=depth,
        grasps=grasps,
        detector=cache,
    )
