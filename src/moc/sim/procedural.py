"""Procedural object library: `proc:<seed>` or `proc:<category>:<seed>` builds a seeded object.

Every object is a union of MuJoCo primitives and small convex meshes, so concave shapes
(mugs, bowls, plate rims) stay hollow for the physics; textures are seeded PNGs written
once into the moc cache directory.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from moc.errors import AssetError, ConfigError
from moc.fileio import atomic_write_bytes, moc_cache_dir
from moc.geometry import matrix_to_quat, quat_to_matrix
from moc.sim.objects import PREFIX_TOKEN, VISUAL_GROUP, ObjectSpec

FloatArray = NDArray[np.float64]

PROCEDURAL_CATEGORIES: tuple[str, ...] = (
    "box",
    "cylinder",
    "bottle",
    "mug",
    "bowl",
    "plate",
    "utensil",
    "irregular",
)

# Bump when the generator changes, so cached textures of an older generator are not reused.
GENERATOR_VERSION = 1
TEXTURE_SIZE_PX = 256
TEXTURE_STYLES: tuple[str, ...] = ("plain", "noise", "stripes", "blobs", "text", "mixed")
_TEXTURE_STYLE_WEIGHTS = (0.2, 0.15, 0.15, 0.2, 0.15, 0.15)
_PALETTES: tuple[str, ...] = ("any", "metal", "ceramic", "wood")

_IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def list_procedural_categories() -> list[str]:
    """The categories `proc:<category>:<seed>` accepts."""
    return list(PROCEDURAL_CATEGORIES)


def procedural_category(seed: int) -> str:
    """The category `proc:<seed>` builds: every block of len(categories) seeds covers all."""
    if seed < 0:
        raise ConfigError(f"procedural seed must be a non-negative integer, got {seed}")
    n = len(PROCEDURAL_CATEGORIES)
    # A seeded permutation per block keeps the mix exactly uniform without a visible period.
    order = np.random.default_rng([seed // n, 0x0B]).permutation(n)
    return PROCEDURAL_CATEGORIES[int(order[seed % n])]


def procedural_object(key: str) -> ObjectSpec:
    """The ObjectSpec for `<seed>` or `<category>:<seed>` (the part after `proc:`)."""
    category_text, sep, seed_text = key.rpartition(":")
    try:
        seed = int(seed_text)
    except ValueError:
        seed = -1
    if seed < 0 or not seed_text.isdigit():
        raise ConfigError(
            f"procedural object key {key!r} must be <seed> or <category>:<seed> with a "
            f"non-negative integer seed, e.g. proc:17 or proc:mug:3; categories: "
            f"{', '.join(PROCEDURAL_CATEGORIES)}"
        )
    if sep:
        if category_text not in PROCEDURAL_CATEGORIES:
            raise ConfigError(
                f"unknown procedural category {category_text!r} in {key!r}; valid categories: "
                f"{', '.join(PROCEDURAL_CATEGORIES)}"
            )
        category = category_text
    else:
        category = procedural_category(seed)
    # The geometry depends on the seed only, so proc:<seed> and proc:<its category>:<seed>
    # are the same object.
    rng = np.random.default_rng(seed)
    builder = _Builder(seed=seed, category=category)
    _BUILDERS[category](rng, builder)
    return builder.finish(name=f"proc:{key}")


# --------------------------------------------------------------------------- parts


@dataclass(frozen=True, kw_only=True)
class _Part:
    """One geom: a primitive (pos + quat in the object frame) or a convex mesh."""

    kind: str  # MuJoCo geom type
    size: tuple[float, ...]
    pos: FloatArray  # (3,) object frame
    quat_wxyz: FloatArray  # (4,)
    volume_m3: float
    lo: FloatArray  # (3,) axis-aligned bounds in the object frame
    hi: FloatArray
    vertices: FloatArray | None = None  # (N, 3) object frame, meshes only


def _box(half_m: tuple[float, float, float], pos: FloatArray, quat: FloatArray) -> _Part:
    rot = quat_to_matrix(quat)
    half = np.abs(rot) @ np.asarray(half_m)
    return _Part(
        kind="box",
        size=half_m,
        pos=pos,
        quat_wxyz=quat,
        volume_m3=8.0 * half_m[0] * half_m[1] * half_m[2],
        lo=pos - half,
        hi=pos + half,
    )


def _cylinder(radius_m: float, half_h_m: float, pos: FloatArray, quat: FloatArray) -> _Part:
    axis = quat_to_matrix(quat)[:, 2]
    half = np.abs(axis) * half_h_m + radius_m * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    return _Part(
        kind="cylinder",
        size=(radius_m, half_h_m),
        pos=pos,
        quat_wxyz=quat,
        volume_m3=math.pi * radius_m**2 * 2.0 * half_h_m,
        lo=pos - half,
        hi=pos + half,
    )


def _capsule(radius_m: float, half_h_m: float, pos: FloatArray, quat: FloatArray) -> _Part:
    axis = quat_to_matrix(quat)[:, 2]
    half = np.abs(axis) * half_h_m + radius_m
    volume = math.pi * radius_m**2 * 2.0 * half_h_m + 4.0 / 3.0 * math.pi * radius_m**3
    return _Part(
        kind="capsule",
        size=(radius_m, half_h_m),
        pos=pos,
        quat_wxyz=quat,
        volume_m3=volume,
        lo=pos - half,
        hi=pos + half,
    )


def _capsule_between(radius_m: float, start: FloatArray, end: FloatArray) -> _Part:
    """A capsule whose segment runs from start to end (object frame)."""
    delta = end - start
    length = float(np.linalg.norm(delta))
    return _capsule(radius_m, length / 2.0, (start + end) / 2.0, _quat_z_to(delta / length))


def _sphere(radius_m: float, pos: FloatArray) -> _Part:
    return _Part(
        kind="sphere",
        size=(radius_m,),
        pos=pos,
        quat_wxyz=_IDENTITY_QUAT,
        volume_m3=4.0 / 3.0 * math.pi * radius_m**3,
        lo=pos - radius_m,
        hi=pos + radius_m,
    )


def _ellipsoid(radii_m: tuple[float, float, float], pos: FloatArray, quat: FloatArray) -> _Part:
    rot = quat_to_matrix(quat)
    half = np.sqrt((rot**2) @ np.asarray(radii_m) ** 2)
    return _Part(
        kind="ellipsoid",
        size=radii_m,
        pos=pos,
        quat_wxyz=quat,
        volume_m3=4.0 / 3.0 * math.pi * radii_m[0] * radii_m[1] * radii_m[2],
        lo=pos - half,
        hi=pos + half,
    )


def _hull(vertices: FloatArray) -> _Part:
    """A convex mesh; MuJoCo takes the hull of the vertices, keeping their coordinates."""
    return _Part(
        kind="mesh",
        size=(),
        pos=np.zeros(3),
        quat_wxyz=_IDENTITY_QUAT,
        volume_m3=float(ConvexHull(vertices).volume),
        lo=vertices.min(axis=0),
        hi=vertices.max(axis=0),
        vertices=vertices,
    )


def _quat_z_to(direction: FloatArray) -> FloatArray:
    """Quaternion turning +z onto a unit direction."""
    rot, _ = Rotation.align_vectors([direction], [[0.0, 0.0, 1.0]])
    return matrix_to_quat(rot.as_matrix())


def _quat_axis_angle(axis: tuple[float, float, float], angle_rad: float) -> FloatArray:
    rot = Rotation.from_rotvec(np.asarray(axis, dtype=np.float64) * angle_rad)
    return matrix_to_quat(rot.as_matrix())


def _random_quat(rng: np.random.Generator) -> FloatArray:
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def _ring_sectors(
    *,
    r_in_bottom: float,
    r_out_bottom: float,
    r_in_top: float,
    r_out_top: float,
    z_bottom: float,
    z_top: float,
    n_sectors: int,
) -> list[_Part]:
    """A (possibly flared) ring split into convex sector pieces, so its inside stays empty."""
    parts = []
    step = 2.0 * math.pi / n_sectors
    # A small angular overlap closes the seams between neighbouring pieces.
    pad = 0.02 * step
    for i in range(n_sectors):
        a0, a1 = i * step - pad, (i + 1) * step + pad
        am = (a0 + a1) / 2.0
        points = []
        for z, r_in, r_out in ((z_bottom, r_in_bottom, r_out_bottom), (z_top, r_in_top, r_out_top)):
            for a in (a0, am, a1):
                points.append((r_out * math.cos(a), r_out * math.sin(a), z))
            for a in (a0, a1):
                points.append((r_in * math.cos(a), r_in * math.sin(a), z))
        parts.append(_hull(np.array(points)))
    return parts


# --------------------------------------------------------------------------- builder


@dataclass(frozen=True, kw_only=True)
class _Look:
    """Surface appearance: a cached texture plus material gloss."""

    texture_path: Path
    specular: float
    shininess: float
    reflectance: float


class _Builder:
    """Collects parts, density, friction and look, then writes the ObjectSpec."""

    def __init__(self, *, seed: int, category: str) -> None:
        self.seed = seed
        self.category = category
        self.parts: list[_Part] = []
        self.density_kg_m3 = 500.0
        self.friction = 0.8
        self.look: _Look | None = None

    def add(self, *parts: _Part) -> None:
        self.parts.extend(parts)

    def set_physics(self, rng: np.random.Generator, density_kg_m3: float) -> None:
        self.density_kg_m3 = density_kg_m3
        self.friction = float(rng.uniform(0.4, 1.2))

    def set_look(self, rng: np.random.Generator, *, palette: str = "any") -> None:
        style = TEXTURE_STYLES[int(rng.choice(len(TEXTURE_STYLES), p=_TEXTURE_STYLE_WEIGHTS))]
        glossy = palette == "metal" or (palette == "ceramic" and rng.random() < 0.6)
        glossy = glossy or rng.random() < 0.25
        if palette == "metal":
            style = "plain" if rng.random() < 0.7 else "noise"
        if glossy:
            specular = float(rng.uniform(0.5, 1.0))
            shininess = float(rng.uniform(0.5, 1.0))
            reflectance = float(rng.uniform(0.05, 0.3))
        else:
            specular = float(rng.uniform(0.0, 0.3))
            shininess = float(rng.uniform(0.0, 0.3))
            reflectance = 0.0
        self.look = _Look(
            texture_path=_texture_file(self.seed, style, palette),
            specular=specular,
            shininess=shininess,
            reflectance=reflectance,
        )

    def finish(self, *, name: str) -> ObjectSpec:
        if self.look is None or not self.parts:
            raise AssertionError("a procedural builder must add parts and set a look")
        lo = np.min([p.lo for p in self.parts], axis=0)
        hi = np.max([p.hi for p in self.parts], axis=0)
        # Body origin: centre of the bounding box's bottom face.
        shift = -np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2]])
        extents = hi - lo
        total_volume = sum(p.volume_m3 for p in self.parts)
        mass_kg = self.density_kg_m3 * total_volume
        look = self.look
        assets = [
            f'<texture name="{PREFIX_TOKEN}tex" type="cube" file="{look.texture_path}"/>',
            f'<material name="{PREFIX_TOKEN}mat" texture="{PREFIX_TOKEN}tex" '
            f'specular="{look.specular:.3f}" shininess="{look.shininess:.3f}" '
            f'reflectance="{look.reflectance:.3f}"/>',
        ]
        geoms = []
        common = (
            f'material="{PREFIX_TOKEN}mat" friction="{self.friction:.3f} 0.01 0.001" '
            f'group="{VISUAL_GROUP}"'
        )
        for i, part in enumerate(self.parts):
            part_mass = mass_kg * part.volume_m3 / total_volume
            geom_name = f"{PREFIX_TOKEN}g{i:02d}"
            if part.kind == "mesh":
                assert part.vertices is not None
                vertex_text = " ".join(_fmt(v) for v in (part.vertices + shift).ravel())
                assets.append(f'<mesh name="{PREFIX_TOKEN}m{i:02d}" vertex="{vertex_text}"/>')
                geoms.append(
                    f'<geom name="{geom_name}" type="mesh" mesh="{PREFIX_TOKEN}m{i:02d}" '
                    f'mass="{part_mass:.6g}" {common}/>'
                )
            else:
                size = " ".join(_fmt(s) for s in part.size)
                pos = " ".join(_fmt(v) for v in part.pos + shift)
                quat = " ".join(f"{q:.6f}" for q in part.quat_wxyz)
                geoms.append(
                    f'<geom name="{geom_name}" type="{part.kind}" size="{size}" pos="{pos}" '
                    f'quat="{quat}" mass="{part_mass:.6g}" {common}/>'
                )
        return ObjectSpec(
            name=name,
            category=self.category,
            mass_kg=float(mass_kg),
            friction=self.friction,
            extents_m=(float(extents[0]), float(extents[1]), float(extents[2])),
            assets_xml="\n".join(assets),
            body_xml="\n".join(geoms),
        )


def _fmt(value: float) -> str:
    text = f"{value:.6f}"
    return "0.000000" if text == "-0.000000" else text


# --------------------------------------------------------------------------- categories


def _build_box(rng: np.random.Generator, b: _Builder) -> None:
    narrow = rng.uniform(0.02, 0.04)
    wide = rng.uniform(0.03, 0.12)
    sx, sy = (narrow, wide) if rng.random() < 0.5 else (wide, narrow)
    sz = rng.uniform(0.02, 0.14)
    b.add(_box((sx / 2, sy / 2, sz / 2), np.array([0.0, 0.0, sz / 2]), _IDENTITY_QUAT))
    b.set_physics(rng, rng.uniform(150.0, 700.0))  # cardboard packs to solid wood
    b.set_look(rng)


def _build_cylinder(rng: np.random.Generator, b: _Builder) -> None:
    radius = rng.uniform(0.01, 0.02)
    height = rng.uniform(0.03, 0.15)
    b.add(_cylinder(radius, height / 2, np.array([0.0, 0.0, height / 2]), _IDENTITY_QUAT))
    b.set_physics(rng, rng.uniform(300.0, 1200.0))
    b.set_look(rng)


def _frustum(r_bottom: float, r_top: float, z_bottom: float, z_top: float) -> _Part:
    angles = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    bottom = np.column_stack([ring * r_bottom, np.full(len(angles), z_bottom)])
    top = np.column_stack([ring * r_top, np.full(len(angles), z_top)])
    return _hull(np.vstack([bottom, top]))


def _build_bottle(rng: np.random.Generator, b: _Builder) -> None:
    body_r = rng.uniform(0.012, 0.02)
    body_h = rng.uniform(0.06, 0.15)
    shoulder_h = rng.uniform(0.01, 0.025)
    neck_r = rng.uniform(0.006, min(0.011, body_r - 0.003))
    neck_h = rng.uniform(0.01, 0.03)
    cap_r = neck_r + rng.uniform(0.001, 0.002)
    cap_h = rng.uniform(0.008, 0.015)
    z = 0.0
    b.add(_cylinder(body_r, body_h / 2, np.array([0.0, 0.0, body_h / 2]), _IDENTITY_QUAT))
    z += body_h
    b.add(_frustum(body_r, neck_r, z, z + shoulder_h))
    z += shoulder_h
    b.add(_cylinder(neck_r, neck_h / 2, np.array([0.0, 0.0, z + neck_h / 2]), _IDENTITY_QUAT))
    z += neck_h
    b.add(_cylinder(cap_r, cap_h / 2, np.array([0.0, 0.0, z + cap_h / 2]), _IDENTITY_QUAT))
    b.set_physics(rng, rng.uniform(300.0, 1000.0))  # a part-filled bottle
    b.set_look(rng)


def _build_mug(rng: np.random.Generator, b: _Builder) -> None:
    radius = rng.uniform(0.035, 0.045)
    height = rng.uniform(0.07, 0.11)
    wall = rng.uniform(0.004, 0.006)
    bottom = rng.uniform(0.005, 0.008)
    b.add(
        *_ring_sectors(
            r_in_bottom=radius - wall,
            r_out_bottom=radius,
            r_in_top=radius - wall,
            r_out_top=radius,
            z_bottom=0.0,
            z_top=height,
            n_sectors=16,
        )
    )
    b.add(
        _cylinder(radius - wall / 2, bottom / 2, np.array([0.0, 0.0, bottom / 2]), _IDENTITY_QUAT)
    )
    # The handle: a C of three capsules on +x, thick enough to pinch.
    bar_r = rng.uniform(0.005, 0.007)
    reach = rng.uniform(0.02, 0.03)
    z_low = height * rng.uniform(0.2, 0.35)
    z_high = height * rng.uniform(0.7, 0.85)
    x_wall = radius - wall / 2
    x_out = radius + reach
    b.add(
        _capsule_between(bar_r, np.array([x_wall, 0.0, z_high]), np.array([x_out, 0.0, z_high])),
        _capsule_between(bar_r, np.array([x_out, 0.0, z_high]), np.array([x_out, 0.0, z_low])),
        _capsule_between(bar_r, np.array([x_out, 0.0, z_low]), np.array([x_wall, 0.0, z_low])),
    )
    ceramic = rng.random() < 0.7
    b.set_physics(rng, rng.uniform(2000.0, 2400.0) if ceramic else rng.uniform(1000.0, 1200.0))
    b.set_look(rng, palette="ceramic" if ceramic else "any")


def _build_bowl(rng: np.random.Generator, b: _Builder) -> None:
    r_bottom = rng.uniform(0.03, 0.05)
    height = rng.uniform(0.04, 0.08)
    flare = math.radians(rng.uniform(25.0, 50.0))
    wall = rng.uniform(0.004, 0.006) / math.cos(flare)  # measured horizontally
    bottom = rng.uniform(0.005, 0.008)
    r_top = r_bottom + height * math.tan(flare)
    b.add(
        *_ring_sectors(
            r_in_bottom=r_bottom - wall,
            r_out_bottom=r_bottom,
            r_in_top=r_top - wall,
            r_out_top=r_top,
            z_bottom=0.0,
            z_top=height,
            n_sectors=20,
        )
    )
    b.add(
        _cylinder(r_bottom - wall / 2, bottom / 2, np.array([0.0, 0.0, bottom / 2]), _IDENTITY_QUAT)
    )
    kind = int(rng.integers(3))
    density = (rng.uniform(2000.0, 2400.0), rng.uniform(1000.0, 1200.0), rng.uniform(600, 800))
    b.set_physics(rng, density[kind])
    b.set_look(rng, palette=("ceramic", "any", "wood")[kind])


def _build_plate(rng: np.random.Generator, b: _Builder) -> None:
    radius = rng.uniform(0.08, 0.13)
    thickness = rng.uniform(0.005, 0.009)
    if rng.random() < 0.6:
        r_flat = radius * rng.uniform(0.7, 0.8)
        rise = rng.uniform(0.008, 0.02)
        rim = rng.uniform(0.004, 0.006)
        b.add(
            _cylinder(r_flat, thickness / 2, np.array([0.0, 0.0, thickness / 2]), _IDENTITY_QUAT),
            *_ring_sectors(
                r_in_bottom=r_flat - rim,
                r_out_bottom=r_flat,
                r_in_top=radius - rim,
                r_out_top=radius,
                z_bottom=0.0,
                z_top=thickness + rise,
                n_sectors=24,
            ),
        )
    else:
        b.add(_cylinder(radius, thickness / 2, np.array([0.0, 0.0, thickness / 2]), _IDENTITY_QUAT))
    ceramic = rng.random() < 0.6
    b.set_physics(rng, rng.uniform(2000.0, 2400.0) if ceramic else rng.uniform(1000.0, 1500.0))
    b.set_look(rng, palette="ceramic" if ceramic else "any")


def _build_utensil(rng: np.random.Generator, b: _Builder) -> None:
    material = int(rng.integers(3))  # steel, plastic, wood
    length = rng.uniform(0.15, 0.20)
    thick = (rng.uniform(0.002, 0.003), rng.uniform(0.003, 0.005), rng.uniform(0.004, 0.006))[
        material
    ]
    handle_len = length * rng.uniform(0.55, 0.65)
    handle_w = rng.uniform(0.01, 0.02)
    head_len = length - handle_len
    x0 = -length / 2
    b.add(
        _box(
            (handle_len / 2, handle_w / 2, thick / 2),
            np.array([x0 + handle_len / 2, 0.0, thick / 2]),
            _IDENTITY_QUAT,
        )
    )
    x_head = x0 + handle_len
    kind = int(rng.integers(3))  # fork, spoon, knife
    if kind == 0:
        neck_len = head_len * 0.3
        head_w = rng.uniform(0.02, 0.028)
        b.add(
            _box(
                (neck_len / 2, head_w / 2, thick / 2),
                np.array([x_head + neck_len / 2, 0.0, thick / 2]),
                _IDENTITY_QUAT,
            )
        )
        n_tines = int(rng.integers(3, 5))
        tine_len = head_len - neck_len
        tine_w = head_w / (2 * n_tines - 1)
        for k in range(n_tines):
            y = -head_w / 2 + tine_w / 2 + 2 * k * tine_w
            b.add(
                _box(
                    (tine_len / 2, tine_w / 2, thick / 2),
                    np.array([x_head + neck_len + tine_len / 2, y, thick / 2]),
                    _IDENTITY_QUAT,
                )
            )
    elif kind == 1:
        bowl_rz = rng.uniform(0.004, 0.006)
        radii = (head_len / 2, rng.uniform(0.014, 0.022), bowl_rz)
        b.add(_ellipsoid(radii, np.array([x_head + head_len / 2, 0.0, bowl_rz]), _IDENTITY_QUAT))
    else:
        blade_w = rng.uniform(0.015, 0.025)
        tip = head_len * rng.uniform(0.2, 0.4)
        outline = [
            (x_head, -blade_w / 2),
            (x_head + head_len - tip, -blade_w / 2),
            (x_head + head_len, blade_w / 2),
            (x_head, blade_w / 2),
        ]
        blade_t = thick * 0.6
        pts = [(x, y, z) for x, y in outline for z in (0.0, blade_t)]
        b.add(_hull(np.array(pts)))
    density = (rng.uniform(7700.0, 8000.0), rng.uniform(950.0, 1200.0), rng.uniform(600, 800))
    b.set_physics(rng, density[material])
    b.set_look(rng, palette=("metal", "any", "wood")[material])


def _build_irregular(rng: np.random.Generator, b: _Builder) -> None:
    if rng.random() < 0.5:
        _irregular_union(rng, b)
    else:
        _irregular_hull(rng, b)
    b.set_physics(rng, rng.uniform(500.0, 1500.0))
    b.set_look(rng)


def _irregular_union(rng: np.random.Generator, b: _Builder) -> None:
    """A flat-bottomed base with a few random primitives stuck to it."""
    if rng.random() < 0.5:
        half = (rng.uniform(0.01, 0.02), rng.uniform(0.015, 0.03), rng.uniform(0.01, 0.025))
        base = _box(half, np.array([0.0, 0.0, half[2]]), _IDENTITY_QUAT)
    else:
        radius, half_h = rng.uniform(0.012, 0.02), rng.uniform(0.01, 0.025)
        base = _cylinder(radius, half_h, np.array([0.0, 0.0, half_h]), _IDENTITY_QUAT)
    b.add(base)
    makers: tuple[Callable[[FloatArray, FloatArray], _Part], ...] = (
        lambda p, q: _box(
            (rng.uniform(0.005, 0.015), rng.uniform(0.005, 0.015), rng.uniform(0.005, 0.02)), p, q
        ),
        lambda p, q: _sphere(rng.uniform(0.008, 0.018), p),
        lambda p, q: _capsule(rng.uniform(0.005, 0.01), rng.uniform(0.008, 0.02), p, q),
        lambda p, q: _cylinder(rng.uniform(0.006, 0.014), rng.uniform(0.005, 0.015), p, q),
        lambda p, q: _ellipsoid(
            (rng.uniform(0.006, 0.016), rng.uniform(0.006, 0.016), rng.uniform(0.006, 0.016)),
            p,
            q,
        ),
    )
    for _ in range(int(rng.integers(1, 4))):
        # Centres over the base footprint keep the centre of mass over the support.
        centre = np.array(
            [
                rng.uniform(base.lo[0], base.hi[0]) * 0.8,
                rng.uniform(base.lo[1], base.hi[1]) * 0.8,
                rng.uniform(0.0, base.hi[2] * 1.3),
            ]
        )
        part = makers[int(rng.integers(len(makers)))](centre, _random_quat(rng))
        if part.lo[2] < 0.0:
            part = _lifted(part, -float(part.lo[2]))
        b.add(part)


def _lifted(part: _Part, dz_m: float) -> _Part:
    lift = np.array([0.0, 0.0, dz_m])
    return _Part(
        kind=part.kind,
        size=part.size,
        pos=part.pos + lift,
        quat_wxyz=part.quat_wxyz,
        volume_m3=part.volume_m3,
        lo=part.lo + lift,
        hi=part.hi + lift,
        vertices=None if part.vertices is None else part.vertices + lift,
    )


def _irregular_hull(rng: np.random.Generator, b: _Builder) -> None:
    """The convex hull of random points, turned onto its stable face."""
    scale = np.array(
        [rng.uniform(0.012, 0.02), rng.uniform(0.02, 0.035), rng.uniform(0.015, 0.035)]
    )
    points = rng.normal(size=(int(rng.integers(8, 17)), 3))
    points = points / np.abs(points).max(axis=0) * scale
    hull = ConvexHull(points)
    centroid = _hull_centroid(points, hull)
    # The face nearest the centroid is always a stable resting face of a convex body.
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    face = int(np.argmin(-(normals @ centroid + offsets)))
    rot, _ = Rotation.align_vectors([[0.0, 0.0, -1.0]], [normals[face]])
    resting = rot.apply(points[hull.vertices])
    resting[:, 2] -= resting[:, 2].min()
    b.add(_hull(resting))


def _hull_centroid(points: FloatArray, hull: ConvexHull) -> FloatArray:
    """Centre of mass of the solid convex hull (sum over tetrahedra from an inner point)."""
    inner = points[hull.vertices].mean(axis=0)
    tri = points[hull.simplices]  # (F, 3, 3)
    vols = np.abs(
        np.einsum("ij,ij->i", tri[:, 0] - inner, np.cross(tri[:, 1] - inner, tri[:, 2] - inner))
    )
    centres = (tri.sum(axis=1) + inner) / 4.0
    return np.asarray((centres * vols[:, None]).sum(axis=0) / vols.sum())


_BUILDERS: dict[str, Callable[[np.random.Generator, _Builder], None]] = {
    "box": _build_box,
    "cylinder": _build_cylinder,
    "bottle": _build_bottle,
    "mug": _build_mug,
    "bowl": _build_bowl,
    "plate": _build_plate,
    "utensil": _build_utensil,
    "irregular": _build_irregular,
}


# --------------------------------------------------------------------------- textures


def _texture_file(seed: int, style: str, palette: str) -> Path:
    """The cached PNG for (seed, style, palette), generated and written once."""
    directory = moc_cache_dir() / "textures"
    path = directory / f"proc-v{GENERATOR_VERSION}-{seed}-{style}-{palette}.png"
    if path.is_file():
        return path
    image_bgr = make_texture(seed, style, palette)
    ok, encoded = cv2.imencode(".png", image_bgr)
    if not ok:
        raise AssetError(f"could not encode the procedural texture {path.name}")
    try:
        atomic_write_bytes(path, bytes(encoded.tobytes()))
    except OSError as exc:
        raise AssetError(
            f"cannot write procedural texture {path} ({exc}); set MOC_CACHE_DIR to a "
            f"writable directory"
        ) from exc
    return path


def _palette_colour(rng: np.random.Generator, palette: str) -> FloatArray:
    """A base colour (B, G, R) in 0..255 for a palette."""
    if palette == "metal":
        grey = rng.uniform(150, 215)
        return np.array([grey + 8, grey + 3, grey])
    if palette == "wood":
        return np.array([rng.uniform(30, 70), rng.uniform(80, 130), rng.uniform(130, 190)])
    if palette == "ceramic" and rng.random() < 0.5:
        light = rng.uniform(200, 250)
        return np.array([light, light, light - rng.uniform(0, 15)])
    hsv = np.array(
        [[[rng.integers(0, 180), rng.integers(60, 230), rng.integers(90, 250)]]], dtype=np.uint8
    )
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0], dtype=np.float64)


def make_texture(seed: int, style: str, palette: str = "any") -> NDArray[np.uint8]:
    """A seeded BGR texture image (S, S, 3): plain, noise, stripes, blobs, text or mixed."""
    if style not in TEXTURE_STYLES or palette not in _PALETTES:
        raise ConfigError(
            f"texture style {style!r} / palette {palette!r} unknown; styles: "
            f"{', '.join(TEXTURE_STYLES)}; palettes: {', '.join(_PALETTES)}"
        )
    rng = np.random.default_rng(
        [seed, TEXTURE_STYLES.index(style), _PALETTES.index(palette), GENERATOR_VERSION]
    )
    size = TEXTURE_SIZE_PX
    base = _palette_colour(rng, palette)
    image = np.empty((size, size, 3), dtype=np.float64)
    image[:] = base
    layers = {"mixed": ("blobs", "stripes", "text", "noise")}.get(style, (style,))
    for layer in layers:
        if layer == "plain":
            image += rng.normal(0.0, 2.0, size=(size, size, 1))
        elif layer == "noise":
            coarse = rng.normal(0.0, 1.0, size=(size // 16, size // 16, 1)).astype(np.float32)
            smooth = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)
            image += 25.0 * smooth[..., None] + rng.normal(0.0, 10.0, size=(size, size, 1))
        elif layer == "stripes":
            stripe_bgr = _palette_colour(rng, "any")
            period = rng.uniform(10, 50)
            angle = rng.uniform(0, math.pi)
            yy, xx = np.mgrid[0:size, 0:size]
            phase = (xx * math.cos(angle) + yy * math.sin(angle)) / period
            mask = (phase % 1.0) < rng.uniform(0.3, 0.6)
            image[mask] = stripe_bgr
        elif layer == "blobs":
            canvas = image.astype(np.uint8)
            for _ in range(int(rng.integers(5, 25))):
                centre = (int(rng.integers(0, size)), int(rng.integers(0, size)))
                axes = (int(rng.integers(5, size // 4)), int(rng.integers(5, size // 4)))
                blob_bgr = tuple(float(c) for c in _palette_colour(rng, "any"))
                cv2.ellipse(canvas, centre, axes, float(rng.uniform(0, 180)), 0, 360, blob_bgr, -1)
            image = canvas.astype(np.float64)
        elif layer == "text":
            canvas = image.astype(np.uint8)
            letters = "ABCDEFGHJKLMNPRSTUVWXYZ0123456789"
            for _ in range(int(rng.integers(3, 9))):
                word = "".join(letters[int(i)] for i in rng.integers(0, len(letters), size=4))
                origin = (int(rng.integers(0, size - 40)), int(rng.integers(20, size)))
                text_bgr = tuple(float(c) for c in _palette_colour(rng, "any"))
                scale = float(rng.uniform(0.5, 1.6))
                thickness = int(rng.integers(1, 4))
                cv2.putText(
                    canvas, word, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, text_bgr, thickness
                )
            image = canvas.astype(np.float64)
    return np.clip(image, 0, 255).astype(np.uint8)
