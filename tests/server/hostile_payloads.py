"""Hostile payloads as bytes, built in code: crafted images, arrays, point clouds, YAML, tars.

Each is small to send and, before the hardening, expensive to check: images that declare
gigapixels, arrays that declare 10^11 elements, YAML that expands to millions of nodes.
"""

from __future__ import annotations

import io
import struct
import tarfile
import zlib
from collections.abc import Iterator

import yaml

from tests.server.modelfiles import reindexed


def png_bytes(width: int, height: int, *, bit_depth: int = 8, colour_type: int = 2) -> bytes:
    """A real, decodable PNG of zeros (streamed through zlib: never width*height in memory)."""
    channels = {0: 1, 2: 3, 4: 2, 6: 4}[colour_type]
    row = b"\x00" * (1 + width * channels * bit_depth // 8)  # filter byte + pixels
    packer = zlib.compressobj(9)
    parts = [packer.compress(row) for _ in range(height)]
    data = b"".join(parts) + packer.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")
    )


def png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header declares width x height and whose data is one empty block."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 16)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
    )


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def jpeg_header(width: int, height: int) -> bytes:
    """The start of a baseline JPEG whose frame header declares width x height."""
    sof = struct.pack(">BHHB", 8, height, width, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
    app0 = b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    return (
        b"\xff\xd8"
        + b"\xff\xe0"
        + struct.pack(">H", len(app0) + 2)
        + app0
        + b"\xff\xc0"
        + struct.pack(">H", len(sof) + 2)
        + sof
        + b"\xff\xd9"
    )


def npy_header(shape: tuple[int, ...], dtype: str = "<f4", payload: bytes = b"") -> bytes:
    """A .npy file whose header declares shape (and carries only payload after it)."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + payload


def ascii_ply(points: int) -> bytes:
    """An ASCII point cloud of points (x y z) lines: compresses to almost nothing."""
    header = (
        "ply\nformat ascii 1.0\n"
        f"element vertex {points}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()
    return header + b"0.000001 0.000001 0.000001\n" * points


def ply_claiming(points: int) -> bytes:
    """A binary point cloud whose header claims points it does not carry."""
    return (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {points}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode() + b"\x00" * 12


def yaml_bomb(levels: int = 7, width: int = 10) -> str:
    """'Billion laughs': each level a list of width aliases of the one before (width**levels)."""
    lines = ["attributes:", "  l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    for k in range(1, levels):
        lines.append(f"  l{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def with_model_yaml_text(
    files: dict[str, bytes], extra: str, *, drop: str = "attributes"
) -> dict[str, bytes]:
    """files with model.yaml re-dumped without key drop, then extra (raw YAML) appended."""
    top = yaml.safe_load(files["model.yaml"])
    top.pop(drop, None)
    text = yaml.safe_dump(top, sort_keys=False) + extra
    return {**files, "model.yaml": text.encode()}


def with_yaml(files: dict[str, bytes], path: str, **changes: object) -> dict[str, bytes]:
    """files with top-level keys of YAML file path changed (dotted keys go deeper)."""
    data = yaml.safe_load(files[path])
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = data
        for key in keys[:-1]:
            node = node[int(key)] if isinstance(node, list) else node[key]
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    dumped = yaml.safe_dump(data, sort_keys=False).encode()
    return reindexed(files, **{path: dumped}) if path != "model.yaml" else {**files, path: dumped}


def replaced(files: dict[str, bytes], **changes: bytes) -> dict[str, bytes]:
    """files with some files' bytes replaced and model.yaml's index made to match."""
    return reindexed(files, **{k.replace("__", "/"): v for k, v in changes.items()})


def tar_with(members: list[tarfile.TarInfo], contents: list[bytes | None], *, gz: bool) -> bytes:
    """A tar of hand-made members (links, devices, odd names) with their contents."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz" if gz else "w") as tar:
        for info, data in zip(members, contents, strict=True):
            tar.addfile(info, None if data is None else io.BytesIO(data))
    return buffer.getvalue()


def gz_tar_of_zeros(name: str, size_bytes: int) -> bytes:
    """A .tar.gz holding one member of size_bytes zeros (a few KB per GB), streamed."""
    packer = zlib.compressobj(9, zlib.DEFLATED, 31)
    out = []
    info = tarfile.TarInfo(name)
    info.size = size_bytes
    out.append(packer.compress(info.tobuf(format=tarfile.USTAR_FORMAT)))
    block = b"\x00" * (1 << 20)
    left = size_bytes + (-size_bytes % 512) + 1024  # the data, its padding, two end blocks
    while left > 0:
        out.append(packer.compress(block[: min(len(block), left)]))
        left -= len(block)
    out.append(packer.flush())
    return b"".join(out)


def zeros(size_bytes: int, chunk: int = 1 << 20) -> Iterator[bytes]:
    """size_bytes zero bytes in chunks (a body streamed, never held)."""
    block = b"\x00" * chunk
    while size_bytes > 0:
        yield block[: min(chunk, size_bytes)]
        size_bytes -= chunk


def manifest_body(entries: int) -> tuple[int, Iterator[bytes]]:
    """(length, chunks) of an upload request listing entries fake files (fixed-width JSON)."""
    head = b'{"model_id": "00000000-0000-4000-8000-000000000abc", "files": ['
    one = '{"path": "f/%09d.png", "sha256": "' + "a" * 64 + '", "size_bytes": 1}'
    width = len(one % 0) + 1  # with its comma
    length = len(head) + entries * width - 1 + 2

    def chunks() -> Iterator[bytes]:
        yield head
        batch: list[str] = []
        for k in range(entries):
            batch.append(one % k)
            if len(batch) == 10_000:
                yield (",".join(batch) + ("," if k < entries - 1 else "")).encode()
                batch = []
        if batch:
            yield ",".join(batch).encode()
        yield b"]}"

    return length, chunks()
