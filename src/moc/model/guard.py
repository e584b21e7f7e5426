"""What reading one model may cost: its file count and a budget for all its images and arrays.

Each decoder bounds one file from its header (moc.model.files); a model of many files each
just under the bound could still cost gigabytes, so `ModelReader` adds up what the headers
declare for the whole model and refuses the file that would take it over
`max_model_pixels` or `max_model_array_bytes`, before decoding that file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from numpy.typing import NDArray

from moc.errors import ModelFormatError
from moc.model import files as mf
from moc.model.fields import Fields, load_yaml
from moc.model.limits import ModelLimits
from moc.model.values import MAX_IMAGE_PX
from moc.model.yaml_guard import NodeBudget

MODEL_YAML = "model.yaml"


def check_file_count(count: int, where: str, limits: ModelLimits) -> None:
    """Refuse a model of more than limits.max_files files (model.yaml included)."""
    if count > limits.max_files:
        raise ModelFormatError(
            f"{where}: {count} files, over the {limits.max_files}-file limit of a model"
        )


def read_indexed(source: Path | bytes, rel: str, size: int) -> bytes:
    """An indexed file's bytes, refused unless it has the index's size (on disk: unread)."""
    if isinstance(source, Path):
        on_disk = source.stat().st_size
        if on_disk != size:
            raise _size_mismatch(rel, size, on_disk)
        source = source.read_bytes()  # checked again below: it may change after the stat
    if len(source) != size:
        raise _size_mismatch(rel, size, len(source))
    return source


def _size_mismatch(rel: str, size: int, actual: int) -> ModelFormatError:
    return ModelFormatError(
        f"{rel}: size mismatch: {MODEL_YAML} says {size} bytes, the file has {actual}"
    )


def read_model_yaml(source: Path | bytes, limits: ModelLimits) -> bytes:
    """model.yaml's bytes; on disk, one over the YAML size limit is refused unread."""
    if isinstance(source, bytes):
        return source  # load_yaml checks its size
    size = source.stat().st_size
    if size > limits.max_yaml_bytes:
        raise ModelFormatError(
            f"{MODEL_YAML}: YAML file is {size} bytes, over the {limits.max_yaml_bytes}-byte limit"
        )
    return source.read_bytes()


class ModelReader:
    """The verified bytes of a model, which of them the section YAMLs have claimed, and what
    decoding them has cost so far."""

    def __init__(
        self, contents: dict[str, bytes], limits: ModelLimits, yaml_nodes: NodeBudget
    ) -> None:
        self.contents = contents
        self.limits = limits
        self.yaml_nodes = yaml_nodes  # what model.yaml already used counts
        self.claimed: set[str] = set()
        self.pixels = 0  # declared pixels of every PNG decoded so far
        self.array_bytes = 0  # declared bytes of every .npy array decoded so far

    def yaml(self, rel: str) -> Fields:
        """The section YAML rel, claimed and loaded within the limits."""
        self.claimed.add(rel)
        return load_yaml(rel, self.contents[rel], self.limits, self.yaml_nodes)

    def require(self, rel: str) -> None:
        """Refuse the model unless rel is one of its files."""
        if rel not in self.contents:
            raise ModelFormatError(
                f"{rel}: required file is missing (not in the {MODEL_YAML} file index)"
            )

    def file(self, entry: Fields, key: str) -> tuple[str, bytes]:
        """The file an entry's field names, claimed: each file serves one entry."""
        rel = entry.get(key)
        mf.check_relative_path(rel, entry.where(key))
        if rel not in self.contents:
            raise entry.error(key, f"names {rel!r}, which is not in the {MODEL_YAML} file index")
        if rel in self.claimed:
            raise entry.error(key, f"names {rel!r}, which another entry already uses")
        self.claimed.add(rel)
        return rel, self.contents[rel]

    def image(self, entry: Fields) -> NDArray[Any]:
        """The RGB PNG an entry names, of the width_px x height_px the entry says."""
        rel, data = self.file(entry, "file")
        width = entry.integer("width_px", min_value=1, max_value=MAX_IMAGE_PX)
        height = entry.integer("height_px", min_value=1, max_value=MAX_IMAGE_PX)
        declared = mf.png_size(data, rel, channels=3, limits=self.limits)
        if declared != (width, height):
            raise ModelFormatError(
                f"{rel}: image is {declared[0]}x{declared[1]} px but {entry.file} field "
                f"'{entry.prefix}' says {width}x{height} px"
            )
        return self.png(rel, data, channels=3)

    def png(self, rel: str, data: bytes, *, channels: int) -> NDArray[Any]:
        """A PNG decoded after its declared pixels are charged to the model's budget."""
        width, height = mf.png_size(data, rel, channels=channels, limits=self.limits)
        self.pixels += width * height
        if self.pixels > self.limits.max_model_pixels:
            raise ModelFormatError(
                f"{rel}: its {width * height} pixels take the model's images to {self.pixels} "
                f"pixels, over the {self.limits.max_model_pixels}-pixel limit of a model"
            )
        return mf.decode_png(data, rel, channels=channels, limits=self.limits)

    def npy(self, rel: str, data: bytes, *, dtype: str, ndim: int) -> NDArray[Any]:
        """A .npy array decoded after its declared bytes are charged to the model's budget."""
        header = mf.npy_header(data, rel, limits=self.limits)
        self.array_bytes += header.nbytes
        if self.array_bytes > self.limits.max_model_array_bytes:
            raise ModelFormatError(
                f"{rel}: its {header.nbytes} bytes take the model's arrays to "
                f"{self.array_bytes} bytes, over the {self.limits.max_model_array_bytes}-byte "
                "limit of a model"
            )
        return mf.decode_npy(data, rel, dtype=dtype, ndim=ndim, limits=self.limits)

    def ply(self, rel: str) -> NDArray[Any]:
        """The point cloud rel, claimed and decoded within the limits."""
        self.require(rel)
        self.claimed.add(rel)
        return mf.decode_ply(self.contents[rel], rel, limits=self.limits)
