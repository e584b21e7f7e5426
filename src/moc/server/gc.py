"""The garbage collector: stale uploads, their staged files, and blobs nothing references.

One run:
1. drops uploads untouched for stale_upload_s (their rows, staged and chunked files);
2. deletes staged files no upload row owns any more, once older than the grace period
   (an archive upload or a refused commit cut off by a crash);
3. deletes temporary files of writes cut off by a crash;
4. lists stored blobs untouched for the grace period, then asks the catalog which of them
   a live (undeleted) version or an open upload names, and deletes the others under the
   store's exclusive lock, re-checking each one's lease first.
Safe against concurrent uploads: a blob someone relies on without a catalog row naming it
yet is leased (touched) under the shared lock, so it is either deleted before the upload
looks (and the upload sends it) or kept; references are read after the candidates are
listed, so a commit that lands in between is seen. `moc serve` runs it every
gc_interval_s in one of its processes at a time; `moc serve gc` runs it once.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import delete, select

from moc.server import db
from moc.server.blobs import BlobStore
from moc.server.catalog import Catalog
from moc.server.db import files, uploads, versions
from moc.server.staging import Staging

LOG = logging.getLogger("moc.server.gc")
BATCH = 1000


@dataclass(frozen=True, kw_only=True)
class GcReport:
    """What one collection did (and how long it took)."""

    stale_uploads: int = 0  # upload rows dropped
    staged_bytes_freed: int = 0  # staged and chunked files of dropped or orphaned uploads
    temporaries: int = 0  # temporary files of cut-off writes
    blobs_checked: int = 0  # stored blobs old enough to be candidates
    blobs_deleted: int = 0
    blob_bytes_freed: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON values."""
        return asdict(self)


def open_uploads(catalog: Catalog) -> dict[str, tuple[datetime, set[str]]]:
    """Every open upload: id -> (when last opened, the digests its manifest names)."""
    with catalog.engine.connect() as conn:
        rows = conn.execute(
            select(uploads.c.id, uploads.c.created_at, uploads.c.touched_at, uploads.c.manifest)
        )
        return {
            str(r.id): (
                r.touched_at or r.created_at,
                {str(e["sha256"]) for e in (r.manifest or []) if isinstance(e, dict)},
            )
            for r in rows
        }


def live_references(catalog: Catalog, digests: Sequence[str]) -> set[str]:
    """Which of digests a live (not deleted) version names as one of its files."""
    found: set[str] = set()
    with catalog.engine.connect() as conn:
        for start in range(0, len(digests), BATCH):
            chunk = list(digests[start : start + BATCH])
            rows = conn.execute(
                select(files.c.sha256)
                .distinct()
                .join(versions, versions.c.seq == files.c.version_seq)
                .where(files.c.sha256.in_(chunk), versions.c.deleted_at.is_(None))
            )
            found.update(str(r.sha256) for r in rows)
    return found


def collect(
    catalog: Catalog,
    store: BlobStore,
    *,
    grace_s: float,
    stale_upload_s: float,
    now: float | None = None,
) -> GcReport:
    """One collection (see the module's description); what it did."""
    started = time.monotonic()
    at = time.time() if now is None else now
    staging = Staging(store)
    stale, staged_freed = _drop_stale_uploads(catalog, staging, at - stale_upload_s)
    staged_freed += _drop_orphaned_staging(catalog, staging, at - grace_s)
    temporaries = store.sweep_temporaries(before=at - grace_s)
    leased_after = at - grace_s
    checked = deleted = freed = 0
    for batch in _batches(d for d, mtime, _ in store.stored() if mtime < leased_after):
        checked += len(batch)
        # Read after the candidates were listed: a commit or an open that lands before this
        # is seen here, one that lands after leases the blob, which the delete re-checks.
        keep = {d for _, (_, named) in open_uploads(catalog).items() for d in named}
        keep |= live_references(catalog, batch)
        count, size = store.delete_unleased(
            [d for d in batch if d not in keep], leased_after=leased_after
        )
        deleted += count
        freed += size
    report = GcReport(
        stale_uploads=stale,
        staged_bytes_freed=staged_freed,
        temporaries=temporaries,
        blobs_checked=checked,
        blobs_deleted=deleted,
        blob_bytes_freed=freed,
        seconds=time.monotonic() - started,
    )
    LOG.info("garbage collection: %s", report)
    return report


def _batches(items: Iterator[str]) -> Iterator[list[str]]:
    batch: list[str] = []
    for item in items:
        batch.append(item)
        if len(batch) >= BATCH:
            yield batch
            batch = []
    if batch:
        yield batch


def _drop_stale_uploads(catalog: Catalog, staging: Staging, before: float) -> tuple[int, int]:
    """Drop uploads neither opened nor sent to since before; (uploads dropped, bytes freed)."""
    active = staging.uploads()
    cutoff = datetime.fromtimestamp(before, UTC)
    stale = [
        upload_id
        for upload_id, (touched, _) in open_uploads(catalog).items()
        if touched.astimezone(UTC) < cutoff and active.get(upload_id, 0.0) < before
    ]
    freed = 0
    for upload_id in stale:
        with db.write_transaction(catalog.engine) as conn:
            conn.execute(delete(uploads).where(uploads.c.id == upload_id))
        freed += staging.discard(upload_id)
    return len(stale), freed


def _drop_orphaned_staging(catalog: Catalog, staging: Staging, before: float) -> int:
    """Delete staged files of uploads no row owns, untouched since before; bytes freed."""
    owned = set(open_uploads(catalog))
    freed = 0
    for upload_id, changed in staging.uploads().items():
        if upload_id not in owned and changed < before:
            freed += staging.discard(upload_id)
    return freed


class PeriodicCollector:
    """A daemon thread running collect every interval_s, in one server process at a time."""

    def __init__(
        self,
        catalog: Catalog,
        store: BlobStore,
        *,
        interval_s: float,
        grace_s: float,
        stale_upload_s: float,
    ) -> None:
        """A collector for catalog and store (start() starts it)."""
        self.catalog = catalog
        self.store = store
        self.interval_s = interval_s
        self.grace_s = grace_s
        self.stale_upload_s = stale_upload_s
        self.runs = 0
        self.last: GcReport | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Run in the background: once soon after start, then every interval_s."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="moc-gc", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread (waits for a run in progress)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=60)
            self._thread = None

    def _loop(self) -> None:
        wait = min(5.0, self.interval_s)
        while not self._stop.wait(wait):
            wait = self.interval_s
            try:
                self.run_once()
            except Exception:  # a failed run is logged and retried next period, never fatal
                LOG.exception("garbage collection failed")

    def run_once(self) -> GcReport | None:
        """Collect now unless another process is collecting (then None)."""
        with _exclusive(self.store) as mine:
            if not mine:
                return None
            self.last = collect(
                self.catalog,
                self.store,
                grace_s=self.grace_s,
                stale_upload_s=self.stale_upload_s,
            )
            self.runs += 1
            return self.last


@contextlib.contextmanager
def _exclusive(store: BlobStore) -> Iterator[bool]:
    """Whether this process may collect now: one collector per data folder at a time."""
    with (store.root / "gc-run.lock").open("a+b") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def describe(report: GcReport) -> str:
    """A one-line summary of a collection for people."""
    return (
        f"{report.stale_uploads} stale upload(s) dropped, "
        f"{report.staged_bytes_freed} staged byte(s) freed, "
        f"{report.blobs_deleted} of {report.blobs_checked} old blob(s) unreferenced and deleted "
        f"({report.blob_bytes_freed} bytes), {report.temporaries} temporary file(s), "
        f"in {report.seconds:.2f} s"
    )
