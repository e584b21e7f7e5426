"""The scan job: scan an object on a robot built by name and write its model folder."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.jobs.common import (
    NO_TRUTH,
    REACH_Z_M,
    TRUTH_KEY,
    ProgressCallback,
    Report,
    calibrated_station,
    calibration_cache_dir,
)
from moc.model import JsonValue, write_model
from moc.perception.registration import registered_frame
from moc.robot import DEFAULT_BACKEND, Robot, TruthReader, open_station
from moc.robot.calibrated import sent_pose
from moc.scan.basic import build_scan, run_scan


def _reached(truth: TruthReader, robot: Robot, table_T_frame: Pose) -> JsonValue:
    """Where the hand truly goes (table x, y, z) sent over a frame, just above the table
    (robot: as the scan saw itself, its calibrated camera and joints)."""
    x_m, y_m = (float(v) for v in table_T_frame.position_m[:2])
    sent = sent_pose(robot, crane_pose(x_m, y_m, REACH_Z_M, 0.0))
    reached = truth.hand_pose_reached(sent).position_m
    return [float(reached[0]), float(reached[1]), float(table_T_frame.position_m[2])]


@dataclass(frozen=True, kw_only=True)
class ScanReport(Report):
    """Where the model went, its id, and the scan's summary (moc.scan.data.ScanResult)."""

    model: str
    model_id: str
    summary: dict[str, Any]
    truth: str | None = None  # NO_TRUTH when the backend has no truth reader

    def to_dict(self) -> dict[str, Any]:
        """The fields `moc scan --json` prints: model, model_id, then the summary's."""
        out: dict[str, Any] = {"model": self.model, "model_id": self.model_id, **self.summary}
        if self.truth is not None:
            out["truth"] = self.truth
        return out


def scan_job(
    *,
    object_name: str,
    kind: str,
    out: Path,
    seed: int = 0,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    supersedes: str | None = None,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> ScanReport:
    """Scan object_name on the named robot backend and write the model folder at out.

    supersedes: the model id of an earlier scan of the same object; the new model is then
    its next version (on the object database too). On a backend with truth, the object's
    true pose at scan time is kept in the model (TRUTH_KEY) for scoring later runs.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} already exists; pass --force to replace it")
    with open_station(robot, seed=seed, **dict(robot_options or {})) as station:
        wall_start = time.perf_counter()
        data = run_scan(
            station.robot,
            station.operator,
            object_name,
            kind=kind,
            seed=seed,
            progress=progress,
            calibration_cache_dir=calibration_cache_dir(),
        )
        extra: dict[str, JsonValue] = {}
        if station.truth is not None:
            # The robot as the scan saw itself (the calibration it just cached).
            seen_by = calibrated_station(station).robot
            pose = station.truth.object_pose(object_name)
            extra[TRUTH_KEY] = {
                "note": "simulator ground truth at scan time, for scoring only",
                "table_T_object": {k: list(v) for k, v in pose.to_dict().items()},
                # Where the hand truly went, sent to each registered frame (in this robot's
                # own frame): the physical spot a later servo on the model must find.
                "registered_reached_m": [
                    _reached(station.truth, seen_by, registered_frame(crop))
                    for crop in data.registration
                ],
            }
    result = build_scan(
        data,
        wall_start_s=wall_start,
        progress=progress,
        supersedes=supersedes,
        extra_attributes=extra,
    )
    path = write_model(result.model, out, overwrite=overwrite)
    return ScanReport(
        model=str(path),
        model_id=result.model.metadata.id,
        summary=result.summary(),
        truth=None if extra else NO_TRUTH,
    )
