"""A catalogue of hostile and careless requests to the object database, and what each must get.

Every kind names the issue item it reproduces (issue 15: 1 memory before the token, 3 costly
checks, 4 refused uploads kept, 5 one lab breaking pages, 6 chunk races, 8 unchecked input,
9 deleted models, 10 photo search, 11 the lesser ones, 0 other bad input) and the statuses
that count as handled. Sizes follow the limits of the server under test, so the tests run
it at small limits and the benchmark at the defaults with the sizes of the review.
tests/server/test_hostile.py runs it on both back ends; benchmarks/server.py --parts hostile
runs it against a real `moc serve` and measures the server's memory meanwhile.
"""

from __future__ import annotations

import hashlib
import json
import math
import tarfile
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import yaml

from moc.server.examples import example_model, model_files, object_view
from moc.server.policy import ServerLimits
from tests.server import hostile_payloads as hp
from tests.server.hostile_transport import Reply, Target
from tests.server.modelfiles import manifest_of, tar_of

API = "/api/v1"
REFUSED = frozenset({400, 401, 403, 404, 405, 408, 409, 413, 415, 422, 429})


@dataclass
class Ctx:
    """The server under test: how to reach it, two labs' tokens, its limits, a stored model."""

    target: Target
    token: str
    other_token: str
    limits: ServerLimits
    stored_id: str = ""
    stored_files: dict[str, bytes] = field(default_factory=dict)
    seed: int = 5000

    def auth(self, token: str | None = None) -> dict[str, str]:
        """The Authorization header of a token (this lab's by default)."""
        return {"Authorization": f"Bearer {token or self.token}"}

    def send(
        self,
        method: str,
        path: str,
        body: hp.Iterator[bytes] | bytes | None = None,
        *,
        token: str | bool | None = True,
        headers: dict[str, str] | None = None,
    ) -> Reply:
        """One request, with this lab's token unless token is False (or another token)."""
        sent = dict(headers or {})
        if token is True:
            sent.update(self.auth())
        elif isinstance(token, str):
            sent.update(self.auth(token))
        return self.target.request(method, path, headers=sent, body=body)

    def fresh(self, **kwargs: Any) -> dict[str, bytes]:
        """The files of a new valid example model (each call another object)."""
        self.seed += 1
        return model_files(example_model(self.seed, **kwargs))

    def archive(self, files: dict[str, bytes], token: str | bool | None = True) -> Reply:
        """Upload files as one .tar.gz."""
        return self.send("POST", f"{API}/models", tar_of(files), token=token)

    def open(self, files: dict[str, bytes], token: str | bool | None = True) -> Reply:
        """Open the upload of files."""
        model_id = yaml.safe_load(files["model.yaml"])["id"]
        body = json.dumps({"model_id": model_id, "files": manifest_of(files)}).encode()
        return self.send(
            "POST",
            f"{API}/uploads",
            body,
            token=token,
            headers={"Content-Type": "application/json"},
        )


@dataclass(frozen=True)
class Attack:
    """One kind of bad input: what it reproduces and which answers count as handled."""

    kind: str
    item: int
    expect: frozenset[int]
    run: Callable[[Ctx], Reply]


@dataclass(frozen=True)
class Outcome:
    """How the server answered one kind."""

    kind: str
    item: int
    status: int
    handled: bool
    seconds: float
    detail: str


def run_attack(ctx: Ctx, attack: Attack) -> Outcome:
    """Run one kind; its outcome (an exception in the client is status 0, unhandled)."""
    try:
        reply = attack.run(ctx)
    except AssertionError as exc:
        return Outcome(attack.kind, attack.item, -1, False, 0.0, f"check failed: {exc}")
    return Outcome(
        attack.kind,
        attack.item,
        reply.status,
        reply.status in attack.expect,
        reply.seconds,
        reply.detail[:200],
    )


def setup(ctx: Ctx) -> None:
    """Store one model of this lab (the target of reading, deleting and file attacks)."""
    files = ctx.fresh()
    reply = ctx.archive(files)
    assert reply.status == 201, reply.detail
    ctx.stored_id = str(reply.json()["model_id"])
    ctx.stored_files = files


# ---------------------------------------------------------------------- item 1: before the token
def _huge_body_no_token(ctx: Ctx) -> Reply:
    size = max(
        5 * ctx.limits.max_request_bytes,
        300 << 20 if ctx.limits.max_request_bytes >= 64 << 20 else 0,
    )
    return ctx.send(
        "POST",
        f"{API}/uploads",
        hp.zeros(size),
        token=False,
        headers={"Content-Length": str(size), "Content-Type": "application/json"},
    )


def _huge_manifest(ctx: Ctx, entries: int, token: bool) -> Reply:
    length, chunks = hp.manifest_body(entries)
    return ctx.send(
        "POST",
        f"{API}/uploads",
        chunks,
        token=token,
        headers={"Content-Length": str(length), "Content-Type": "application/json"},
    )


def _chunked_no_length(ctx: Ctx) -> Reply:
    return ctx.send(
        "POST",
        f"{API}/uploads/{'a' * 32}/bundle",
        hp.zeros(ctx.limits.max_request_bytes + (1 << 20)),
    )


def _entries_over_request_limit(limits: ServerLimits) -> int:
    """The review's 2-million-entry manifest at default limits; over the request limit else."""
    return 2_000_000 if limits.max_request_bytes >= 64 << 20 else limits.max_request_bytes // 50


def _entries_over_manifest_limit(limits: ServerLimits) -> int:
    return limits.max_manifest_bytes // 110 + 100


def _too_many_files(ctx: Ctx) -> Reply:
    files = [
        {"path": f"f/{k}.png", "sha256": "a" * 64, "size_bytes": 1}
        for k in range(ctx.limits.max_files + 1)
    ]
    files.append({"path": "model.yaml", "sha256": "a" * 64, "size_bytes": 1})
    body = json.dumps({"model_id": "00000000-0000-4000-8000-00000000000f", "files": files})
    if len(body) > ctx.limits.max_manifest_bytes:
        body = body[: ctx.limits.max_manifest_bytes]  # then it is the size limit that refuses
    return ctx.send(
        "POST", f"{API}/uploads", body.encode(), headers={"Content-Type": "application/json"}
    )


def _json_nested(ctx: Ctx) -> Reply:
    depth = min(200_000, ctx.limits.max_manifest_bytes // 2 - 8)
    body = b"[" * depth + b"]" * depth
    return ctx.send("POST", f"{API}/uploads", body, headers={"Content-Type": "application/json"})


def _post_json(path: str, body: bytes, token: bool = True) -> Callable[[Ctx], Reply]:
    return lambda ctx: ctx.send(
        "POST", path, body, token=token, headers={"Content-Type": "application/json"}
    )


def _put_first_missing(ctx: Ctx, body: Callable[[int], bytes]) -> Reply:
    """PUT body(announced size) as the first file a new upload still needs."""
    opened = ctx.open(ctx.fresh()).json()
    entry = opened["missing"][0]
    url = f"{API}/uploads/{opened['upload_id']}/blobs/{entry['sha256']}"
    return ctx.send("PUT", url, body(entry["size_bytes"]))


def _put_longer_than_announced(ctx: Ctx) -> Reply:
    return _put_first_missing(ctx, lambda size: b"x" * (size + 10))


# ---------------------------------------------------------------------- item 3: costly checks
def _archive_of(
    make: Callable[[Ctx, dict[str, bytes]], dict[str, bytes]],
) -> Callable[[Ctx], Reply]:
    return lambda ctx: ctx.archive(make(ctx, ctx.fresh()))


def _big_crops(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    side = (
        math.isqrt(ctx.limits.model.max_image_pixels) * 4
        if ctx.limits.model.max_image_pixels < 1 << 22
        else 8192
    )
    png = hp.png_bytes(side, side)
    changes = {f"crops__{k:03d}.png": png for k in range(4)}
    edited = hp.replaced(files, **changes)
    for k in range(4):
        edited = hp.with_yaml(
            edited,
            "crops/crops.yaml",
            **{f"crops__{k}__width_px": side, f"crops__{k}__height_px": side},
        )
    return edited


def _rgba16(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    side = 8192 if ctx.limits.model.max_image_pixels >= 1 << 22 else 1024
    png = hp.png_bytes(side, side, bit_depth=16, colour_type=6)
    return hp.replaced(files, **{"crops__000.png": png})


def _declared_gigapixels(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    return hp.replaced(files, **{"crops__001.png": hp.png_header_only(100_000, 100_000)})


def _ascii_cloud(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    limit = ctx.limits.model.max_ply_bytes
    # The review's 95 MiB cloud at default limits; else half again the limit (under the
    # file limit, so it is the point-cloud check that refuses it).
    points = 3 * limit // 2 // 27 if limit < 64 << 20 else 95 * (1 << 20) // 27
    cloud = hp.ascii_ply(points)
    edited = hp.replaced(files, **{"depth__pointcloud.ply": cloud})
    return hp.with_yaml(edited, "depth/depth.yaml", point_count=points)


def _claimed_points(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    edited = hp.replaced(files, **{"depth__pointcloud.ply": hp.ply_claiming(10**10)})
    return hp.with_yaml(edited, "depth/depth.yaml", point_count=10**10)


def _npy_claim(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    edited = hp.replaced(
        files, **{"depth__heightmap.npy": hp.npy_header((316_228, 316_228), payload=b"\x00" * 64)}
    )
    return hp.with_yaml(edited, "depth/depth.yaml", shape=[316_228, 316_228])


def _npy_object(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    return hp.replaced(
        files, **{"depth__heightmap.npy": hp.npy_header((7, 7), dtype="|O", payload=b"\x80\x04N.")}
    )


def _detector(dtype: str) -> Callable[[Ctx, dict[str, bytes]], dict[str, bytes]]:
    def make(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
        array = hp.npy_header((2, 2), payload=b"\x00" * 16)
        spec = {
            "arrays": {
                "vectors": {"file": "detector/vectors.npy", "dtype": dtype, "shape": [2, 2]}
            },
            "params": {},
        }
        return hp.replaced(
            files,
            **{
                "detector__vectors.npy": array,
                "detector__detector.yaml": yaml.safe_dump(spec).encode(),
            },
        )

    return make


def _yaml_text(extra: str) -> Callable[[Ctx, dict[str, bytes]], dict[str, bytes]]:
    return lambda ctx, files: hp.with_model_yaml_text(files, extra)


def _deep_yaml(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    return hp.with_model_yaml_text(files, "attributes:\n  deep: " + "[" * 5000 + "]" * 5000 + "\n")


def _many_aliases(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    return hp.with_model_yaml_text(
        files, "attributes:\n  a: &a 1\n  b: [" + ", ".join(["*a"] * 5000) + "]\n"
    )


def _huge_yaml(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    size = ctx.limits.model.max_yaml_bytes + 1024
    return hp.with_model_yaml_text(files, "attributes:\n  pad: '" + "x" * size + "'\n")


def _member_over_blob_limit(ctx: Ctx) -> Reply:
    size = max(
        ctx.limits.max_blob_bytes + 1, 1 << 30 if ctx.limits.max_blob_bytes >= 256 << 20 else 0
    )
    return ctx.send("POST", f"{API}/models", hp.gz_tar_of_zeros("crops/000.png", size))


def _model_over_pixel_budget(ctx: Ctx, files: dict[str, bytes]) -> dict[str, bytes]:
    lim = ctx.limits.model
    side = math.isqrt(lim.max_image_pixels)
    count = lim.max_model_pixels // (side * side) + 2
    png = hp.png_bytes(side, side)
    top = yaml.safe_load(files["crops/crops.yaml"])
    first = top["crops"][0]
    entries, changes = [], {}
    for k in range(count):
        entries.append({**first, "file": f"crops/{k:03d}.png", "width_px": side, "height_px": side})
        changes[f"crops/{k:03d}.png"] = png
    top["crops"] = entries
    changes["crops/crops.yaml"] = yaml.safe_dump(top, sort_keys=False).encode()
    return hp.replaced(files, **{k.replace("/", "__"): v for k, v in changes.items()})


# ---------------------------------------------------------------------- item 4: refused, kept
def _refused_commit(ctx: Ctx) -> Reply:
    """A model refused at its commit (bundle + commit in one request)."""
    files = hp.with_yaml(ctx.fresh(), "model.yaml", scan_kind="teleported")
    opened = ctx.open(files).json()
    bundle = _bundle(files, [m["sha256"] for m in opened["missing"]])
    return ctx.send("POST", f"{API}/uploads/{opened['upload_id']}/bundle?commit=true", bundle)


def _bundle(files: dict[str, bytes], digests: list[str]) -> bytes:
    by_digest = {hashlib.sha256(b).hexdigest(): b for b in files.values()}
    members, contents = [], []
    for digest in digests:
        info = tarfile.TarInfo(digest)
        info.size = len(by_digest[digest])
        members.append(info)
        contents.append(by_digest[digest])
    return hp.tar_with(members, contents, gz=False)


def _tiny_files_without_model_yaml(ctx: Ctx) -> Reply:
    count = min(2000, ctx.limits.max_files - 1)
    files = {f"junk/{k:05d}.bin": b"x" for k in range(count)}
    return ctx.send("POST", f"{API}/models", tar_of(files))


def _archive_too_many_members(ctx: Ctx) -> Reply:
    files = {f"junk/{k:05d}.bin": b"" for k in range(ctx.limits.max_files + 2)}
    return ctx.send("POST", f"{API}/models", tar_of(files))


# ---------------------------------------------------------------------- item 6: chunk races
def _chunk_race(ctx: Ctx) -> Reply:
    """Two chunks for the same offset at once: one lands, the other is refused; not wedged."""
    files = ctx.fresh()
    opened = ctx.open(files).json()
    entry = max(opened["missing"], key=lambda m: m["size_bytes"])
    data = next(b for b in files.values() if hashlib.sha256(b).hexdigest() == entry["sha256"])
    url = f"{API}/uploads/{opened['upload_id']}/blobs/{entry['sha256']}"
    half = len(data) // 2
    replies: list[Reply] = []

    def send() -> None:
        replies.append(ctx.send("PATCH", url, data[:half], headers={"Upload-Offset": "0"}))

    threads = [threading.Thread(target=send) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    landed = [r for r in replies if r.status == 200]
    assert len(landed) == 1, (
        f"{len(landed)} of 4 racing chunks landed: {[r.status for r in replies]}"
    )
    rest = ctx.send("PATCH", url, data[half:], headers={"Upload-Offset": str(half)})
    assert rest.status == 200 and rest.json()["complete"], rest.detail
    return next(r for r in replies if r.status != 200)


def _patch(offset: str, body: bytes = b"abc", *, past: bool = False) -> Callable[[Ctx], Reply]:
    def run(ctx: Ctx) -> Reply:
        files = ctx.fresh()
        opened = ctx.open(files).json()
        entry = opened["missing"][0]
        payload = b"z" * (entry["size_bytes"] + 1) if past else body
        return ctx.send(
            "PATCH",
            f"{API}/uploads/{opened['upload_id']}/blobs/{entry['sha256']}",
            payload,
            headers={"Upload-Offset": offset},
        )

    return run


def _corrupt_chunked_then_resent(ctx: Ctx) -> Reply:
    files = ctx.fresh()
    opened = ctx.open(files).json()
    entry = opened["missing"][0]
    url = f"{API}/uploads/{opened['upload_id']}/blobs/{entry['sha256']}"
    bad = ctx.send("PATCH", url, b"\x00" * entry["size_bytes"], headers={"Upload-Offset": "0"})
    data = next(b for b in files.values() if hashlib.sha256(b).hexdigest() == entry["sha256"])
    again = ctx.send("PATCH", url, data, headers={"Upload-Offset": "0"})
    assert again.status == 200 and again.json()["complete"], again.detail
    return bad


# ---------------------------------------------------------------------- item 9: deleted models
def _push_again_after_delete(ctx: Ctx) -> Reply:
    files = ctx.fresh()
    first = ctx.archive(files)
    model_id = first.json()["model_id"]
    assert ctx.send("DELETE", f"{API}/models/{model_id}").status == 200
    gone = ctx.send("GET", f"{API}/models/{model_id}")
    assert gone.status == 404 and "#" not in gone.detail, gone.detail
    opened = ctx.open(files)
    assert opened.status == 201, opened.detail
    again = ctx.archive(files)
    assert again.status in (200, 201), again.detail
    back = ctx.send("GET", f"{API}/models/{model_id}")
    assert back.status == 200 and back.json()["is_latest"], back.detail
    return ctx.send("DELETE", f"{API}/models/{model_id}", token=ctx.other_token)


def _other_files_after_delete(ctx: Ctx) -> Reply:
    files = ctx.fresh()
    model_id = ctx.archive(files).json()["model_id"]
    ctx.send("DELETE", f"{API}/models/{model_id}")
    changed = hp.with_yaml(files, "model.yaml", name="another name")
    reply = ctx.open(changed)
    assert "#" not in reply.detail, reply.detail
    return reply


# ---------------------------------------------------------------------- item 10: photos
def _jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    ok, data = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    assert ok
    return bytes(data.tobytes())


def _noise_jpeg(ctx: Ctx) -> Reply:
    side = (
        4096 if ctx.limits.max_photo_pixels >= 1 << 24 else math.isqrt(ctx.limits.max_photo_pixels)
    )
    rgb = np.random.default_rng(4).integers(0, 256, (side, side, 3), dtype=np.uint8)
    return ctx.send("POST", f"{API}/search/photo", _jpeg(rgb, 75))


def _photo(body: bytes) -> Callable[[Ctx], Reply]:
    return lambda ctx: ctx.send("POST", f"{API}/search/photo", body)


def _anonymous_photo_flood(ctx: Ctx) -> Reply:
    photo = _jpeg(object_view(3, 10.0, size_px=96))
    last = Reply(0)
    for _ in range(ctx.limits.anonymous_burst + 3):
        last = ctx.send("POST", f"{API}/search/photo", photo, token=False)
        if last.status == 429:
            assert int(last.headers.get("retry-after", "0")) >= 1, last.headers
            break
    return last


# ---------------------------------------------------------------------- item 11: the lesser ones
def _host_reflection(ctx: Ctx) -> Reply:
    reply = ctx.send("GET", f"{API}/models/", headers={"Host": "evil.example"})
    assert "evil.example" not in reply.headers.get("location", ""), reply.headers
    assert "evil.example" not in reply.body.decode("utf-8", "replace"), reply.body[:200]
    return reply


def _file_headers(ctx: Ctx) -> Reply:
    reply = ctx.send("GET", f"{API}/models/{ctx.stored_id}/files/model.yaml")
    assert reply.headers.get("x-content-type-options") == "nosniff", reply.headers
    assert reply.headers.get("content-disposition", "").startswith("attachment"), reply.headers
    assert "sandbox" in reply.headers.get("content-security-policy", ""), reply.headers
    return reply


def _page_headers(ctx: Ctx) -> Reply:
    reply = ctx.send("GET", "/", headers={"Accept": "text/html"})
    for name in ("x-content-type-options", "content-security-policy", "x-frame-options"):
        assert name in reply.headers, f"{name} missing from {sorted(reply.headers)}"
    return reply


# ---------------------------------------------------------------------- item 0: other bad input
def _concurrent_open(ctx: Ctx) -> Reply:
    """Ten clients open the upload of one new model at once: one upload, no error."""
    files = ctx.fresh()
    replies: list[Reply] = []
    threads = [threading.Thread(target=lambda: replies.append(ctx.open(files))) for _ in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ids = {r.json()["upload_id"] for r in replies if r.status == 201}
    assert [r.status for r in replies] == [201] * 10, [(r.status, r.detail) for r in replies]
    assert len(ids) == 1, ids
    return replies[0]


def _mismatched_id(ctx: Ctx) -> Reply:
    files = ctx.fresh()
    body = json.dumps(
        {"model_id": "00000000-0000-4000-8000-00000000abcd", "files": manifest_of(files)}
    )
    opened = ctx.send(
        "POST", f"{API}/uploads", body.encode(), headers={"Content-Type": "application/json"}
    ).json()
    bundle = _bundle(files, [m["sha256"] for m in opened["missing"]])
    return ctx.send("POST", f"{API}/uploads/{opened['upload_id']}/bundle?commit=true", bundle)


def _supersedes(which: str) -> Callable[[Ctx], Reply]:
    def run(ctx: Ctx) -> Reply:
        other = which == "other-lab"
        target = ctx.stored_id if other else "00000000-0000-4000-8000-0000000000ee"
        files = ctx.fresh(supersedes=target)
        return ctx.archive(files, token=ctx.other_token if other else True)

    return run


def _member(
    name: str, kind: bytes = tarfile.REGTYPE, link: str = "", data: bytes | None = b"x"
) -> Callable[[Ctx], Reply]:
    def run(ctx: Ctx) -> Reply:
        info = tarfile.TarInfo(name)
        info.type = kind
        info.linkname = link
        info.size = len(data) if data is not None and kind == tarfile.REGTYPE else 0
        body = hp.tar_with([info], [data if kind == tarfile.REGTYPE else None], gz=True)
        return ctx.send("POST", f"{API}/models", body)

    return run


def _manifest(
    files: list[dict[str, Any]], model_id: str = "00000000-0000-4000-8000-000000000001"
) -> Callable[[Ctx], Reply]:
    body = json.dumps({"model_id": model_id, "files": files}).encode()
    return _post_json(f"{API}/uploads", body)


def _get(
    path: str, token: bool = False, headers: dict[str, str] | None = None
) -> Callable[[Ctx], Reply]:
    return lambda ctx: ctx.send(
        "GET", path.replace("{stored}", ctx.stored_id), token=token, headers=headers
    )


def _truncated_archive(ctx: Ctx) -> Reply:
    return ctx.send("POST", f"{API}/models", tar_of(ctx.fresh())[:-200])


def _bad_index(ctx: Ctx) -> Reply:
    files = ctx.fresh()
    return ctx.archive({**files, "crops/000.png": files["crops/001.png"]})


def _bundle_attack(mutate: str) -> Callable[[Ctx], Reply]:
    def run(ctx: Ctx) -> Reply:
        files = ctx.fresh()
        opened = ctx.open(files).json()
        digest = opened["missing"][0]["sha256"]
        info = tarfile.TarInfo(digest if mutate != "stranger" else "b" * 64)
        data = next(b for b in files.values() if hashlib.sha256(b).hexdigest() == digest)
        if mutate == "wrong-bytes":
            data = bytes(len(data))
        if mutate == "wrong-size":
            data = data + b"extra"
        info.size = len(data)
        body = b"not a tar at all" if mutate == "not-tar" else hp.tar_with([info], [data], gz=False)
        return ctx.send("POST", f"{API}/uploads/{opened['upload_id']}/bundle", body)

    return run


def _commit_missing(ctx: Ctx) -> Reply:
    opened = ctx.open(ctx.fresh()).json()
    return ctx.send("POST", f"{API}/uploads/{opened['upload_id']}/commit")


def _other_labs_upload(ctx: Ctx) -> Reply:
    opened = ctx.open(ctx.fresh()).json()
    return ctx.send("GET", f"{API}/uploads/{opened['upload_id']}", token=ctx.other_token)


def _put_wrong_sha(ctx: Ctx) -> Reply:
    return _put_first_missing(ctx, lambda size: b"y" * size)


def _model_yaml(**changes: object) -> Callable[[Ctx], Reply]:
    return _archive_of(lambda ctx, files: hp.with_yaml(files, "model.yaml", **changes))


def _section(path: str, **changes: object) -> Callable[[Ctx], Reply]:
    return _archive_of(lambda ctx, files: hp.with_yaml(files, path, **changes))


A = Attack
R = REFUSED
_ID = "00000000-0000-4000-8000-000000000001"
_DIGEST = "a" * 64
# fmt: off
ATTACKS: tuple[Attack, ...] = (
    # 1: memory before the token
    A("upload-body-300mib-no-token", 1, frozenset({413}), _huge_body_no_token),
    A("manifest-2m-entries", 1, frozenset({413}), lambda c: _huge_manifest(c, _entries_over_request_limit(c.limits), True)),
    A("manifest-2m-entries-no-token", 1, frozenset({413}), lambda c: _huge_manifest(c, _entries_over_request_limit(c.limits), False)),
    A("manifest-over-manifest-limit", 1, frozenset({413}), lambda c: _huge_manifest(c, _entries_over_manifest_limit(c.limits), True)),
    A("manifest-over-limit-no-token", 1, frozenset({401}), lambda c: _huge_manifest(c, _entries_over_manifest_limit(c.limits), False)),
    A("bundle-chunked-over-request-limit", 1, frozenset({404, 413}), _chunked_no_length),
    A("manifest-too-many-files", 1, frozenset({413}), _too_many_files),
    A("manifest-json-nested-200k", 1, frozenset({400, 422}), _json_nested),
    A("manifest-not-json", 1, frozenset({400}), _post_json(f"{API}/uploads", b"\xff\xfe not json")),
    A("manifest-json-array", 1, frozenset({422}), _post_json(f"{API}/uploads", b"[1, 2, 3]")),
    A("manifest-files-not-list", 1, frozenset({422}), _post_json(f"{API}/uploads", json.dumps({"model_id": _ID, "files": "all"}).encode())),
    A("upload-no-token", 1, frozenset({401}), _post_json(f"{API}/uploads", b"{}", token=False)),
    A("upload-bad-token", 1, frozenset({401}), lambda c: c.send("POST", f"{API}/uploads", b"{}", token="moc_forged")),
    A("upload-malformed-authorization", 1, frozenset({401}), lambda c: c.send("POST", f"{API}/uploads", b"{}", token=False, headers={"Authorization": "Basic abc"})),
    A("upload-giant-token", 1, frozenset({401}), lambda c: c.send("POST", f"{API}/uploads", b"{}", token="moc_" + "x" * 6000)),
    A("content-length-not-a-number", 1, frozenset({400}), lambda c: c.send("POST", f"{API}/uploads", b"{}", headers={"Content-Length": "12abc"})),
    A("put-blob-longer-than-announced", 1, frozenset({413}), _put_longer_than_announced),
    A("archive-body-over-request-limit", 1, frozenset({413}), lambda c: c.send("POST", f"{API}/models", hp.zeros(c.limits.max_request_bytes + 1), headers={"Content-Length": str(c.limits.max_request_bytes + 1)})),
    A("photo-body-over-limit", 1, frozenset({413}), lambda c: c.send("POST", f"{API}/search/photo", hp.zeros(c.limits.max_photo_bytes + 1), headers={"Content-Length": str(c.limits.max_photo_bytes + 1)})),
    # 3: small uploads that cost CPU or memory while checked
    A("yaml-alias-bomb-7x10", 3, frozenset({422}), _archive_of(_yaml_text(hp.yaml_bomb(7, 10)))),
    A("yaml-alias-bomb-9x9", 3, frozenset({422}), _archive_of(_yaml_text(hp.yaml_bomb(9, 9)))),
    A("yaml-self-alias", 3, frozenset({422}), _archive_of(_yaml_text("attributes: &a\n  me: *a\n"))),
    A("yaml-self-alias-list", 3, frozenset({422}), _archive_of(_yaml_text("attributes:\n  x: &x [*x]\n"))),
    A("yaml-deep-nesting", 3, frozenset({422}), _archive_of(_deep_yaml)),
    A("yaml-many-aliases", 3, frozenset({422}), _archive_of(_many_aliases)),
    A("yaml-over-size-limit", 3, frozenset({413, 422}), _archive_of(_huge_yaml)),
    A("yaml-two-documents", 3, frozenset({422}), _archive_of(_yaml_text("---\nname: second\n"))),
    A("png-8192-crops", 3, frozenset({422}), _archive_of(_big_crops)),
    A("png-16bit-rgba", 3, frozenset({422}), _archive_of(_rgba16)),
    A("png-declares-10-gigapixels", 3, frozenset({422}), _archive_of(_declared_gigapixels)),
    A("png-over-model-pixel-budget", 3, frozenset({422}), _archive_of(_model_over_pixel_budget)),
    A("ply-ascii-95mib", 3, frozenset({413, 422}), _archive_of(_ascii_cloud)),
    A("ply-claims-10g-points", 3, frozenset({422}), _archive_of(_claimed_points)),
    A("npy-declares-1e11-elements", 3, frozenset({422}), _archive_of(_npy_claim)),
    A("npy-object-dtype", 3, frozenset({422}), _archive_of(_npy_object)),
    A("detector-dtype-absurd-shape", 3, frozenset({422}), _archive_of(_detector("(100000000000)f4"))),
    A("detector-dtype-object", 3, frozenset({422}), _archive_of(_detector("O"))),
    A("detector-dtype-garbage", 3, frozenset({422}), _archive_of(_detector("f4, i8; drop table"))),
    A("archive-member-1gib-zeros", 3, frozenset({413}), _member_over_blob_limit),
    # 4: refused uploads kept
    A("refused-at-commit", 4, frozenset({422}), _refused_commit),
    A("archive-2000-files-no-model-yaml", 4, frozenset({400}), _tiny_files_without_model_yaml),
    A("archive-too-many-members", 4, frozenset({413}), _archive_too_many_members),
    A("archive-invalid-model", 4, frozenset({422}), _model_yaml(scan_kind="teleported")),
    # 5: one lab breaking pages for everyone
    A("robot-time-1e308", 5, frozenset({422}), _model_yaml(phases__scan__robot_time_s=1.0e308)),
    A("robot-time-over-a-year", 5, frozenset({422}), _model_yaml(phases__scan__robot_time_s=4.0e7)),
    A("human-time-negative", 5, frozenset({422}), _model_yaml(phases__scan__human_time_s=-1.0)),
    A("grasp-x-1e300", 5, frozenset({422}), _section("grasps.yaml", proposals__0__x_m=1.0e300)),
    A("intrinsics-fx-1e300", 5, frozenset({422}), _model_yaml(intrinsics__fx_px=1.0e300)),
    A("crop-robot-time-1e308", 5, frozenset({422}), _section("crops/crops.yaml", crops__0__robot_time_s=1.0e308)),
    A("attributes-infinity", 5, frozenset({422}), _archive_of(_yaml_text("attributes:\n  x: .inf\n"))),
    A("attributes-huge-integer", 5, frozenset({422}), _archive_of(_yaml_text("attributes:\n  x: 1000000000000000000000000000000\n"))),
    A("created-year-9999", 5, frozenset({422}), _model_yaml(created="9999-06-01T00:00:00Z")),
    A("created-overflows-utc", 8, frozenset({422}), _model_yaml(created="9999-12-31T23:59:59-05:00")),
    A("created-year-1", 8, frozenset({422}), _model_yaml(created="0001-01-01T00:00:00+01:00")),
    # 6: chunk races
    A("patch-same-offset-racing", 6, frozenset({400}), _chunk_race),
    A("patch-offset-ahead", 6, frozenset({400}), _patch("5")),
    A("patch-past-announced-size", 6, frozenset({400}), _patch("0", past=True)),
    A("patch-negative-offset", 6, frozenset({422}), _patch("-1")),
    A("patch-offset-2-to-70", 6, frozenset({422}), _patch(str(2**70))),
    A("patch-offset-not-a-number", 6, frozenset({422}), _patch("zero")),
    A("patch-corrupt-then-resent", 6, frozenset({422}), _corrupt_chunked_then_resent),
    # 8: 500s from unchecked input
    A("since-edge-with-offset", 8, frozenset({400}), _get(f"{API}/models?since=0001-01-01T00:00:00%2B01:00")),
    A("until-edge-with-offset", 8, frozenset({400}), _get(f"{API}/models?until=9999-12-31T23:59:59-05:00")),
    A("since-naive", 8, frozenset({400}), _get(f"{API}/models?since=2026-01-01T00:00:00")),
    A("since-not-a-date", 8, frozenset({422}), _get(f"{API}/models?since=yesterday")),
    A("cursor-huge-integer", 8, frozenset({400}), _get(f"{API}/models?cursor=MjAyNi0wMS0wMVQwMDowMDowMCswMDowMHw5OTk5OTk5OTk5OTk5OTk5OTk5OTk5OTk5")),
    A("cursor-edge-date", 8, frozenset({400}), _get(f"{API}/models?cursor=OTk5OS0xMi0zMVQyMzo1OTo1OS0wNTowMHwx")),
    A("cursor-garbage", 8, frozenset({400}), _get(f"{API}/models?cursor=%21%21%21")),
    A("cursor-too-long", 8, frozenset({422}), _get(f"{API}/models?cursor={'A' * 300}")),
    A("q-with-nul", 8, frozenset({400}), _get(f"{API}/models?q=mug%00")),
    A("lab-with-nul", 8, frozenset({400}), _get(f"{API}/models?lab=a%00b")),
    A("robot-with-nul", 8, frozenset({400}), _get(f"{API}/models?robot=%00")),
    A("model-path-with-nul", 8, frozenset({400}), _get(f"{API}/models/%00")),
    A("file-path-with-nul", 8, frozenset({400}), _get(f"{API}/models/{{stored}}/files/model%00.yaml")),
    A("name-with-nul", 8, frozenset({422}), _model_yaml(name="mug\x00")),
    A("tag-with-nul", 8, frozenset({422}), _model_yaml(tags=["ok", "bad\x00tag"])),
    A("description-with-escape", 8, frozenset({422}), _model_yaml(description="\x1b[31mred")),
    A("site-with-nul", 8, frozenset({422}), _model_yaml(site="lab\x00")),
    A("ten-clients-open-one-model", 8, frozenset({201}), _concurrent_open),
    A("page-query-with-nul", 8, frozenset({400}), _get("/?q=%00", headers={"Accept": "text/html"})),
    A("page-since-edge", 8, frozenset({400}), _get("/?since=0001-01-01T00:00:00%2B01:00", headers={"Accept": "text/html"})),
    A("page-cursor-garbage", 8, frozenset({400}), _get("/?cursor=%21", headers={"Accept": "text/html"})),
    A("limit-zero", 8, frozenset({422}), _get(f"{API}/models?limit=0")),
    A("limit-huge", 8, frozenset({422}), _get(f"{API}/models?limit=99999999999999999999")),
    A("scan-kind-unknown", 8, frozenset({400}), _get(f"{API}/models?scan_kind=xray")),
    A("has-experiences-maybe", 8, frozenset({422}), _get(f"{API}/models?has_experiences=maybe")),
    A("model-id-not-uuid", 8, frozenset({400}), _get(f"{API}/models/not-a-uuid")),
    A("model-id-10k-chars", 8, frozenset({400}), _get(f"{API}/models/{'m' * 10_000}")),
    A("object-id-not-uuid", 8, frozenset({400, 404}), _get(f"{API}/objects/..%2F..%2Fetc")),
    A("file-path-traversal", 8, frozenset({400, 404}), _get(f"{API}/models/{{stored}}/files/../../etc/passwd")),
    A("file-path-over-255", 8, frozenset({404}), _get(f"{API}/models/{{stored}}/files/{'p' * 400}")),
    # 9: deleted models
    A("push-again-after-delete", 9, frozenset({403}), _push_again_after_delete),
    A("other-files-after-delete", 9, frozenset({409}), _other_files_after_delete),
    A("delete-unknown-model", 9, frozenset({404}), lambda c: c.send("DELETE", f"{API}/models/{_ID}")),
    A("delete-without-token", 9, frozenset({401}), lambda c: c.send("DELETE", f"{API}/models/{c.stored_id}", token=False)),
    # 10: photo search
    A("photo-4096-noise-jpeg", 10, frozenset({200}), _noise_jpeg),
    A("photo-jpeg-declares-65535", 10, frozenset({413}), _photo(hp.jpeg_header(65535, 65535))),
    A("photo-png-declares-20000", 10, frozenset({413}), _photo(hp.png_header_only(20000, 20000))),
    A("photo-not-an-image", 10, frozenset({415}), _photo(b"GIF89a" + b"\x00" * 64)),
    A("photo-empty", 10, frozenset({415}), _photo(b"")),
    A("photo-truncated-jpeg", 10, frozenset({400}), lambda c: c.send("POST", f"{API}/search/photo", _jpeg(object_view(2, 0.0, size_px=200))[:300])),
    A("photo-too-small", 10, frozenset({400}), lambda c: c.send("POST", f"{API}/search/photo", _jpeg(object_view(2, 0.0, size_px=8)))),
    A("photo-top-zero", 10, frozenset({422}), lambda c: c.send("POST", f"{API}/search/photo?top=0", _jpeg(object_view(2, 0.0, size_px=64)))),
    # 11: the lesser ones
    A("host-header-reflection", 11, frozenset({404}), _host_reflection),
    A("file-download-headers", 11, frozenset({200}), _file_headers),
    A("page-security-headers", 11, frozenset({200}), _page_headers),
    A("unknown-method", 11, frozenset({405}), lambda c: c.send("PATCH", f"{API}/stats")),
    A("unknown-route", 11, frozenset({404}), _get(f"{API}/nothing-here")),
    # 0: other bad input
    A("bundle-not-a-tar", 0, frozenset({400}), _bundle_attack("not-tar")),
    A("bundle-member-not-in-upload", 0, frozenset({404}), _bundle_attack("stranger")),
    A("bundle-member-wrong-size", 0, frozenset({400}), _bundle_attack("wrong-size")),
    A("bundle-member-wrong-bytes", 0, frozenset({422}), _bundle_attack("wrong-bytes")),
    A("put-blob-wrong-sha256", 0, frozenset({422}), _put_wrong_sha),
    A("put-blob-unknown-upload", 0, frozenset({404}), lambda c: c.send("PUT", f"{API}/uploads/{'c' * 32}/blobs/{_DIGEST}", b"x")),
    A("another-labs-upload", 0, frozenset({404}), _other_labs_upload),
    A("commit-with-files-missing", 0, frozenset({409}), _commit_missing),
    A("upload-id-with-slashes", 0, frozenset({404, 400}), lambda c: c.send("GET", f"{API}/uploads/..%2F..%2Fsha256")),
    A("archive-symlink-member", 0, frozenset({400}), _member("model.yaml", tarfile.SYMTYPE, "/etc/passwd")),
    A("archive-hardlink-member", 0, frozenset({400}), _member("model.yaml", tarfile.LNKTYPE, "../x")),
    A("archive-device-member", 0, frozenset({400}), _member("model.yaml", tarfile.CHRTYPE)),
    A("archive-fifo-member", 0, frozenset({400}), _member("model.yaml", tarfile.FIFOTYPE)),
    A("archive-absolute-member", 0, frozenset({400}), _member("/etc/cron.d/x")),
    A("archive-dotdot-member", 0, frozenset({400}), _member("a/../../x")),
    A("archive-hidden-member", 0, frozenset({400}), _member(".ssh/authorized_keys")),
    A("archive-backslash-member", 0, frozenset({400}), _member("crops\\000.png")),
    A("archive-truncated", 0, frozenset({400}), _truncated_archive),
    A("archive-not-a-tar", 0, frozenset({400}), lambda c: c.send("POST", f"{API}/models", b"PK\x03\x04 a zip")),
    A("archive-empty", 0, frozenset({400}), lambda c: c.send("POST", f"{API}/models", tar_of({}))),
    A("archive-checksum-mismatch", 0, frozenset({422}), _bad_index),
    A("archive-no-token", 0, frozenset({401}), lambda c: c.archive(c.fresh(), token=False)),
    A("manifest-path-traversal", 0, frozenset({400}), _manifest([{"path": "../x", "sha256": _DIGEST, "size_bytes": 1}])),
    A("manifest-absolute-path", 0, frozenset({400}), _manifest([{"path": "/etc/x", "sha256": _DIGEST, "size_bytes": 1}])),
    A("manifest-duplicate-path", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": 1}] * 2)),
    A("manifest-bad-sha256", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": "../../x", "size_bytes": 1}])),
    A("manifest-negative-size", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": -5}])),
    A("manifest-bool-size", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": True}])),
    A("manifest-file-over-limit", 0, frozenset({413}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": 1 << 40}])),
    A("manifest-model-over-limit", 0, frozenset({413}), lambda c: _manifest([{"path": f"f{k}.npy", "sha256": _DIGEST, "size_bytes": c.limits.max_blob_bytes} for k in range(c.limits.max_model_bytes // c.limits.max_blob_bytes + 1) ] + [{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": 1}])(c)),
    A("manifest-unknown-field", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": 1, "x": 1}])),
    A("manifest-no-model-yaml", 0, frozenset({400}), _manifest([{"path": "a.png", "sha256": _DIGEST, "size_bytes": 1}])),
    A("manifest-model-id-not-uuid", 0, frozenset({400}), _manifest([{"path": "model.yaml", "sha256": _DIGEST, "size_bytes": 1}], "robert'); DROP TABLE labs;--")),
    A("commit-id-mismatch", 0, frozenset({422}), _mismatched_id),
    A("supersedes-other-labs-object", 0, frozenset({403}), _supersedes("other-lab")),
    A("supersedes-unknown-model", 0, frozenset({422}), _supersedes("unknown")),
    A("same-id-by-another-lab", 0, frozenset({409}), lambda c: c.archive(c.stored_files, token=c.other_token)),
    A("same-id-other-files", 0, frozenset({409}), lambda c: c.archive(hp.with_yaml(c.stored_files, "model.yaml", name="changed"))),
)
# fmt: on
