"""How much of a model's files a reader will decode: one policy for every reader.

A model folder can come from anywhere (another lab's robot, a server, an archive), so
what a reader spends on it is bounded before the work, from what the files declare: a
YAML document's nodes once aliases are expanded, an image's pixels from its header, a
point cloud's points, an array's bytes from its .npy header. The same limits hold in
`read_model`, `moc model validate`, `moc pull` and the server, so a model one accepts the
others accept too. The defaults leave a basic scan (about 170 files, 144 crops of some
hundred pixels a side, a height map of some thousand cells) far inside every bound.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from moc.errors import ConfigError

MIB = 1024 * 1024


@dataclass(frozen=True, kw_only=True)
class ModelLimits:
    """The most a model's files may ask a reader to parse, decode or hold."""

    max_files: int = 4096  # files in a model folder, model.yaml included
    # A basic scan's largest YAML (grasps.yaml) is 170 kB of 11,700 nodes; a learned model
    # adds about 10 nodes an attempt. Building a document costs ~15 us a node, so the node
    # limits also bound the CPU a model's YAML may take (300k nodes: about 5 s).
    max_yaml_bytes: int = 4 * MIB  # one YAML file
    max_yaml_nodes: int = 200_000  # nodes of one YAML document, aliases expanded
    max_model_yaml_nodes: int = 300_000  # nodes of all of a model's YAML documents
    max_yaml_aliases: int = 100  # alias references in one YAML document
    max_yaml_depth: int = 64  # nesting of lists and mappings
    max_image_side_px: int = 8192  # one image, either side, from its header
    max_image_pixels: int = 4 * MIB  # one image (width x height), from its header
    # A basic scan: 149 images of at most 145x145 px, 2.8 Mpx in all; 2.2 MB of arrays.
    max_model_pixels: int = 32 * MIB  # every image of a model together (96 MiB decoded)
    max_points: int = 4_000_000  # points of the point cloud
    max_ply_bytes: int = 64 * MIB  # the point cloud's file
    max_array_bytes: int = 64 * MIB  # one .npy array, from its header
    max_model_array_bytes: int = 128 * MIB  # every .npy array of a model together

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ModelLimits.{spec.name} must be an integer >= 1, got {value!r}")

    def to_dict(self) -> dict[str, int]:
        """The limits as a plain mapping (for JSON settings)."""
        return {spec.name: int(getattr(self, spec.name)) for spec in fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, object]) -> ModelLimits:
        """Limits from to_dict's mapping; unknown names are a ConfigError listing the known."""
        known = {spec.name for spec in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                f"unknown model limit(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**values)  # type: ignore[arg-type]


DEFAULT_LIMITS = ModelLimits()
