"""YCB objects (`ycb:<id>`, e.g. `ycb:025_mug`): textured visual mesh plus coacd collision parts.

Lookup order: $MOC_YCB_DIR, the copies packaged in moc/assets/ycb, then `../shared/assets/ycb`
beside the repository root when it exists.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from moc.errors import AssetError
from moc.sim.objects import COLLISION_GROUP, PREFIX_TOKEN, VISUAL_GROUP, ObjectSpec

FloatArray = NDArray[np.float64]

PACKAGED_YCB_DIR = Path(__file__).resolve().parents[1] / "assets" / "ycb"
# A development checkout sits beside shared/; a user's clone does not, so this may be None.
_SHARED_CANDIDATE = Path(__file__).resolve().parents[3].parent / "shared" / "assets" / "ycb"
SHARED_YCB_DIR: Path | None = _SHARED_CANDIDATE if _SHARED_CANDIDATE.is_dir() else None

MANIFEST_NAME = "manifest_mass_origin.json"
VISUAL_MESH = "textured.obj"
TEXTURE_PNG = "texture_map_1024.png"

# The six objects of the table-setting task, packaged with moc.
TABLE_SETTING_OBJECTS: tuple[str, ...] = (
    "025_mug",
    "024_bowl",
    "029_plate",
    "030_fork",
    "031_spoon",
    "032_knife",
)

_CATEGORIES = {
    "025_mug": "mug",
    "024_bowl": "bowl",
    "029_plate": "plate",
    "030_fork": "utensil",
    "031_spoon": "utensil",
    "032_knife": "utensil",
}
_DEFAULT_FRICTION = 0.8
_FRICTIONS = {"025_mug": 0.7, "024_bowl": 0.7, "029_plate": 0.7}


def ycb_search_dirs() -> list[Path]:
    """The directories searched for YCB objects, in order."""
    dirs: list[Path] = []
    explicit = os.environ.get("MOC_YCB_DIR")
    if explicit:
        dirs.append(Path(explicit).expanduser().resolve())
    dirs.append(PACKAGED_YCB_DIR)
    if SHARED_YCB_DIR is not None:
        dirs.append(SHARED_YCB_DIR)
    return dirs


def available_ycb_objects() -> list[str]:
    """Ids of every YCB object found in the search directories (e.g. `025_mug`)."""
    found: set[str] = set()
    for directory in ycb_search_dirs():
        if directory.is_dir():
            found.update(p.parent.name for p in directory.glob(f"*/{VISUAL_MESH}"))
    return sorted(found)


def ycb_object(object_id: str) -> ObjectSpec:
    """The ObjectSpec of a YCB object, standing in its natural upright pose."""
    searched = ycb_search_dirs()
    folder = next(
        (d / object_id for d in searched if (d / object_id / VISUAL_MESH).is_file()), None
    )
    if folder is None:
        available = available_ycb_objects()
        raise AssetError(
            f"YCB object {object_id!r} not found; searched "
            f"{', '.join(str(d) for d in searched)}. Set MOC_YCB_DIR to a folder holding "
            f"<id>/{VISUAL_MESH} (for example a copy of the YCB google_16k set). Available: "
            f"{', '.join(available) if available else '(none)'}"
        )
    return _build_spec(folder, _mass_kg(object_id, folder.parent, searched))


def _mass_kg(object_id: str, root: Path, searched: list[Path]) -> float:
    """The object's mass from the manifest beside it, else from any searched manifest."""
    for directory in [root, *searched]:
        manifest = directory / MANIFEST_NAME
        if not manifest.is_file():
            continue
        try:
            entries = json.loads(manifest.read_text(encoding="utf-8"))
            if object_id in entries:
                return float(entries[object_id]["mass_kg"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise AssetError(f"{manifest}: unreadable mass for {object_id!r} ({exc})") from exc
    raise AssetError(
        f"no mass for YCB object {object_id!r}: add it to {MANIFEST_NAME} in "
        f"{root} (searched {', '.join(str(d) for d in searched)})"
    )


@functools.lru_cache(maxsize=256)
def _obj_vertices(path: Path) -> FloatArray:
    """The vertex positions (N, 3) of an OBJ file, in the file's coordinates."""
    try:
        with path.open(encoding="utf-8") as handle:
            rows = [line.split()[1:4] for line in handle if line.startswith("v ")]
    except OSError as exc:
        raise AssetError(f"cannot read mesh {path}: {exc}") from exc
    if not rows:
        raise AssetError(f"mesh {path} has no vertices")
    return np.asarray(rows, dtype=np.float64)


def _build_spec(folder: Path, mass_kg: float) -> ObjectSpec:
    object_id = folder.name
    texture = folder / TEXTURE_PNG
    if not texture.is_file():
        raise AssetError(
            f"YCB object {object_id!r} in {folder} has no {TEXTURE_PNG} (MuJoCo loads PNG "
            f"textures, not JPEG): downscale texture_map.jpg to a 1024×1024 PNG there"
        )
    visual_path = folder / VISUAL_MESH
    # Objects that are convex anyway may ship no decomposition: the visual mesh's hull
    # (which MuJoCo takes for collisions) is then the single collision part.
    collision_paths = sorted((folder / "collision").glob("collision_*.obj")) or [visual_path]
    visual_v = _obj_vertices(visual_path)
    parts_v = [_obj_vertices(p) for p in collision_paths]
    every_v = np.vstack([visual_v, *parts_v])
    lo, hi = every_v.min(axis=0), every_v.max(axis=0)
    # MuJoCo re-centres each mesh on its own inertial frame but moves the geom frame by the
    # same amount, so vertices keep their file coordinates; one shared geom offset then puts
    # the bounding box's bottom-face centre at the body origin for visual and collision alike.
    offset = -np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2]])
    pos = " ".join(f"{v:.6f}" for v in offset)
    volumes = np.array([_hull_volume(v) for v in parts_v])
    masses = mass_kg * volumes / volumes.sum()
    friction = _FRICTIONS.get(object_id, _DEFAULT_FRICTION)
    glossy = _CATEGORIES.get(object_id) == "utensil"
    specular, shininess = (0.6, 0.6) if glossy else (0.2, 0.2)
    assets = [
        f'<texture name="{PREFIX_TOKEN}tex" type="2d" file="{texture}"/>',
        f'<material name="{PREFIX_TOKEN}mat" texture="{PREFIX_TOKEN}tex" '
        f'specular="{specular}" shininess="{shininess}"/>',
        f'<mesh name="{PREFIX_TOKEN}visual" file="{visual_path}"/>',
    ]
    geoms = [
        f'<geom name="{PREFIX_TOKEN}visual" type="mesh" mesh="{PREFIX_TOKEN}visual" '
        f'material="{PREFIX_TOKEN}mat" pos="{pos}" mass="0" contype="0" conaffinity="0" '
        f'group="{VISUAL_GROUP}"/>'
    ]
    for i, (path, part_mass) in enumerate(zip(collision_paths, masses, strict=True)):
        assets.append(f'<mesh name="{PREFIX_TOKEN}col{i:02d}" file="{path}"/>')
        geoms.append(
            f'<geom name="{PREFIX_TOKEN}col{i:02d}" type="mesh" mesh="{PREFIX_TOKEN}col{i:02d}" '
            f'pos="{pos}" mass="{part_mass:.6g}" friction="{friction:.3f} 0.01 0.001" '
            f'rgba="0.5 0.5 0.9 0.4" group="{COLLISION_GROUP}"/>'
        )
    extents = hi - lo
    return ObjectSpec(
        name=f"ycb:{object_id}",
        category=_CATEGORIES.get(object_id, "ycb"),
        mass_kg=mass_kg,
        friction=friction,
        extents_m=(float(extents[0]), float(extents[1]), float(extents[2])),
        assets_xml="\n".join(assets),
        body_xml="\n".join(geoms),
    )


def _hull_volume(vertices: FloatArray) -> float:
    try:
        return float(ConvexHull(vertices).volume)
    except (QhullError, ValueError):  # a degenerate (flat) part gets no share of the mass
        return 1e-12
