"""The photo part: example objects indexed by the server, queried with new photographs.

10^3 objects: real example models pushed and indexed by the server's PhotoIndex; 10^4:
detector vectors of the same example views computed here and loaded with
PhotoIndex.add_vectors over synthetic catalog rows. Queries are new views (object_view at a
random yaw with pixel noise) posted over HTTP; top-1 = the best result is the object
photographed. Baseline: Detector.predict on the same vectors in-process.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import random
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from common import load_average, log

from .ingest import pusher
from .process import served
from .shared import migrate, stats_ms, write_folder
from .synthetic import BulkLoader, World

PHOTO_VIEWS = 4  # crops per example object (example_model's default)
PHOTO_NOISE = 4.0  # grey levels of pixel noise on query views


def _describe_views(seeds: list[int]) -> np.ndarray:
    """Detector vectors (len(seeds), PHOTO_VIEWS, D) of example objects' scan views."""
    import cv2

    from moc.perception.detector import Detector
    from moc.server.examples import object_view

    cv2.setNumThreads(1)  # one process per core: OpenCV's own threads would oversubscribe
    detector = Detector()
    out = np.zeros((len(seeds), PHOTO_VIEWS, detector.dim), dtype=np.float32)
    for i, seed in enumerate(seeds):
        for v in range(PHOTO_VIEWS):
            # Exactly example_model's crops: object_view at 360 v / views, 48 px.
            out[i, v] = detector.describe(object_view(seed, 360.0 * v / PHOTO_VIEWS, size_px=48))
    return out


def describe_example_views(count: int, workers: int) -> np.ndarray:
    """_describe_views of seeds 0..count-1, in worker processes."""
    seeds = list(range(count))
    if workers <= 1:
        return _describe_views(seeds)
    chunks = [seeds[i : i + 500] for i in range(0, count, 500)]
    with mp.get_context("spawn").Pool(workers) as pool:
        parts = pool.map(_describe_views, chunks)
    return np.concatenate(parts)


def photo_queries(seed: int, n: int, objects: int) -> list[tuple[int, bytes, np.ndarray]]:
    """n (object seed, PNG bytes, RGB) new views: a random yaw with pixel noise."""
    import cv2

    from moc.server.examples import object_view

    rng = random.Random(seed)
    out = []
    for k in range(n):
        obj = rng.randrange(objects)
        rgb = object_view(obj, rng.uniform(0.0, 360.0), noise=PHOTO_NOISE, rng_seed=seed + k)
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("PNG encoding failed")
        out.append((obj, png.tobytes(), rgb))
    return out


def time_photo(
    url: str,
    queries: list[tuple[int, bytes, np.ndarray]],
    ids: list[str],
    *,
    warmup: int,
    token: str,
) -> dict[str, Any]:
    """POST each query photo; top-1/top-5 accuracy and latency (after warmup requests).

    The queries carry a lab's token, as a robot's do: anonymous photo searches are rate
    limited (ServerLimits.anonymous_rate_per_s), and the limiter is not what is measured.
    """
    import httpx2

    headers = {"Authorization": f"Bearer {token}"}
    with httpx2.Client(base_url=url, timeout=600.0, headers=headers) as client:
        t = time.perf_counter()
        first = client.post("/api/v1/search/photo", params={"top": 5}, content=queries[0][1])
        first.raise_for_status()
        first_s = time.perf_counter() - t
        for _obj, png, _rgb in queries[1:warmup]:
            client.post("/api/v1/search/photo", params={"top": 5}, content=png).raise_for_status()
        samples, top1, top5 = [], 0, 0
        indexed = 0
        for obj, png, _rgb in queries:
            t = time.perf_counter()
            response = client.post("/api/v1/search/photo", params={"top": 5}, content=png)
            samples.append(time.perf_counter() - t)
            response.raise_for_status()
            body = response.json()
            ranked = [r["object_id"] for r in body["results"]]
            indexed = body["indexed_objects"]
            top1 += bool(ranked) and ranked[0] == ids[obj]
            top5 += ids[obj] in ranked
    return {
        "queries": len(queries),
        "indexed_objects": indexed,
        "top1": round(top1 / len(queries), 4),
        "top5": round(top5 / len(queries), 4),
        "latency": stats_ms(samples),
        "first_query_s": round(first_s, 2),
        "warmup_queries": warmup,
    }


def predict_alone(
    vectors: np.ndarray, queries: list[tuple[int, bytes, np.ndarray]]
) -> dict[str, Any]:
    """Detector.predict in-process on the same vectors: accuracy and latency (the baseline)."""
    from moc.perception.detector import Detector

    detector = Detector()
    for i in range(len(vectors)):
        detector.add_vectors(f"obj-{i}", vectors[i])
    samples, top1 = [], 0
    for obj, _png, rgb in queries:
        t = time.perf_counter()
        matches = detector.predict(rgb, top=5)
        samples.append(time.perf_counter() - t)
        top1 += matches[0].label == f"obj-{obj}"
    return {"top1": round(top1 / len(queries), 4), "latency": stats_ms(samples)}


def refresh_cost(url: str) -> dict[str, Any]:
    """What every photo query's PhotoIndex.refresh reads when nothing is new: latest_since."""
    from sqlalchemy import func, select

    from moc.server.catalog import Catalog
    from moc.server.db import make_engine, versions

    catalog = Catalog(make_engine(url))
    with catalog.engine.connect() as conn:
        top = int(conn.execute(select(func.max(versions.c.seq))).scalar_one())
    samples, rows = [], 0
    for _ in range(20):
        t = time.perf_counter()
        rows = len(catalog.latest_since(max(0, top - 512)))
        samples.append(time.perf_counter() - t)
    catalog.engine.dispose()
    return {"rows_read": rows, "latency": stats_ms(samples)}


def write_photo_models(count: int, root: Path) -> tuple[list[Path], list[str], list[np.ndarray]]:
    """count real example models written under root: (folders, model ids, their detector
    vectors (PHOTO_VIEWS, D) each)."""
    from moc.perception.detector import Detector
    from moc.server.examples import example_model, model_files

    detector = Detector()
    folders, ids, vectors = [], [], []
    for obj in range(count):
        model = example_model(obj, views=PHOTO_VIEWS, detector=detector, name=f"photo object {obj}")
        folder = root / model.metadata.id
        write_folder(model_files(model), folder)
        folders.append(folder)
        ids.append(model.metadata.id)
        assert model.detector is not None
        vectors.append(model.detector.arrays["vectors"])
    return folders, ids, vectors


def push_all(url: str, token: str, folders: list[Path]) -> None:
    """Push every folder, 8 clients at once (each a share of them)."""

    def push_share(part: list[Path]) -> None:
        push, close, _ = pusher(url, token)
        for folder in part:
            push(folder)
        close()

    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(push_share, [folders[i::8] for i in range(8)]))


def run_photo_uploaded(args: argparse.Namespace, count: int, work: Path) -> dict[str, Any]:
    """Photo search over count real example models pushed to a server and indexed by it."""
    data_dir = work / f"photo-{count}" / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    (token,) = migrate(url, "photo-lab")
    t = time.perf_counter()
    folders, ids, vectors = write_photo_models(count, work / f"photo-{count}" / "models")
    generate_s = time.perf_counter() - t
    queries = photo_queries(args.seed + count, args.photo_queries, count)
    with served(data_dir, None) as server:
        t = time.perf_counter()
        push_all(server.url, token, folders)
        upload_s = time.perf_counter() - t
        measured = time_photo(server.url, queries, ids, warmup=5, token=token)
    return {
        "objects": count,
        "indexing": "real example models pushed through the upload API (8 clients); the "
        "server's PhotoIndex indexes them (their cached detector vectors) on the first query",
        "views_per_object": PHOTO_VIEWS,
        "generate_s": round(generate_s, 1),
        "upload_s": round(upload_s, 1),
        **measured,
        "refresh_per_query": refresh_cost(url),
        "detector_alone": predict_alone(np.stack(vectors), queries),
        "load_average": load_average(),
    }


def run_photo_vectors(
    args: argparse.Namespace, count: int, world: World, work: Path
) -> dict[str, Any]:
    """Photo search over count objects: synthetic catalog rows plus precomputed vectors."""
    data_dir = work / f"photo-{count}" / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    (token,) = migrate(url, "photo-lab")
    loader = BulkLoader(url, world, args.seed + 17)
    loader.grow(count)
    loader.close()
    t = time.perf_counter()
    vectors = describe_example_views(count, args.workers)
    describe_s = time.perf_counter() - t
    log(f"photo {count}: {count * PHOTO_VIEWS} views described in {describe_s:.0f} s")
    ids = [object_id for object_id, _seq in loader.latest]
    vector_file = work / f"photo-{count}" / "vectors.npz"
    np.savez(
        vector_file,
        ids=np.asarray(ids),
        seqs=np.asarray([seq for _id, seq in loader.latest], dtype=np.int64),
        vectors=vectors,
    )
    queries = photo_queries(args.seed + count, args.photo_queries, count)
    with served(data_dir, None, photo_vectors=vector_file) as server:
        # PhotoIndex.refresh starts from seq 0 and advances ~512 versions a query when
        # nothing is new: warm-up queries bring it to the end of the catalog first.
        warmup = 10 + (loader.seq // 500)
        measured = time_photo(server.url, queries, ids, warmup=warmup, token=token)
    return {
        "objects": count,
        "indexing": "synthetic catalog rows (bulk-inserted as in the search benchmark) and "
        "detector vectors of each example object's scan views (object_view at 0/90/180/270 "
        f"deg, 48 px, as example_model makes them) computed here with Detector.describe in "
        f"{args.workers} processes and loaded with PhotoIndex.add_vectors at server start",
        "views_per_object": PHOTO_VIEWS,
        "describe_s": round(describe_s, 1),
        **measured,
        "refresh_per_query": refresh_cost(url),
        "detector_alone": predict_alone(vectors, queries),
        "load_average": load_average(),
    }
