"""What the routes of one server process share: settings, storage, catalog, limiters."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from moc.server.blobs import BlobStore
from moc.server.catalog import Catalog
from moc.server.db import make_engine
from moc.server.gc import PeriodicCollector
from moc.server.ingest import UploadLimits
from moc.server.photo import PhotoIndex, PhotoLimits
from moc.server.ratelimit import MemoryBudget, RateLimiter, Slots
from moc.server.settings import ServerSettings
from moc.server.staging import Staging


@dataclass(frozen=True, kw_only=True)
class Services:
    """One server process's storage, catalog, photo index, limiters and collector."""

    settings: ServerSettings
    blobs: BlobStore
    staging: Staging
    catalog: Catalog
    photos: PhotoIndex
    validation: MemoryBudget  # models being validated at once
    anonymous: RateLimiter  # expensive routes without a token, per client address
    photo_slots: Slots  # photos described at once
    collector: PeriodicCollector

    @property
    def upload_limits(self) -> UploadLimits:
        """The counts and sizes a model's files are checked against before storing."""
        lim = self.settings.limits
        return UploadLimits(
            max_files=min(lim.max_files, lim.model.max_files),
            max_blob_bytes=lim.max_blob_bytes,
            max_model_bytes=lim.max_model_bytes,
        )

    @property
    def photo_limits(self) -> PhotoLimits:
        """What a photo sent to search by may be."""
        lim = self.settings.limits
        return PhotoLimits(
            max_bytes=lim.max_photo_bytes,
            max_pixels=lim.max_photo_pixels,
            side_px=lim.photo_side_px,
        )


def build_services(settings: ServerSettings) -> Services:
    """Open (and migrate) the server's storage and catalog for settings."""
    data_dir = Path(settings.data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    limits = settings.limits
    blobs = BlobStore(data_dir / "blobs", max_blob_bytes=limits.max_blob_bytes)
    catalog = Catalog(make_engine(settings.resolved_database_url))
    catalog.migrate()
    catalog.analyze()  # fresh planner statistics: search plans depend on them
    return Services(
        settings=settings,
        blobs=blobs,
        staging=Staging(blobs),
        catalog=catalog,
        photos=PhotoIndex(catalog, blobs, views_per_object=settings.photo_views_per_object),
        validation=MemoryBudget(limits.validation_budget_bytes),
        anonymous=RateLimiter(rate_per_s=limits.anonymous_rate_per_s, burst=limits.anonymous_burst),
        photo_slots=Slots(limits.photo_slots, wait_s=limits.photo_wait_s, what="photo searches"),
        collector=PeriodicCollector(
            catalog,
            blobs,
            interval_s=limits.gc_interval_s,
            grace_s=limits.gc_grace_s,
            stale_upload_s=limits.stale_upload_s,
        ),
    )
