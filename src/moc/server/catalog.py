"""The catalog: labs and tokens, uploads, object versions, search and statistics (SQL).

Every write is one transaction, so a model is either fully recorded (version, files,
search terms, the object's latest pointer) or not at all. Records are plain JSON-ready
dicts.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, case, delete, func, select, update
from sqlalchemy.engine import Connection
from sqlalchemy.exc import IntegrityError

from moc.server import db, migrations
from moc.server.db import files, labs, objects, terms, uploads, versions
from moc.server.ingest import MAX_TERMS, FileEntry, RequestError, VersionInfo, terms_of
from moc.server.labs import Lab, Tokens, check_lab_name
from moc.server.search import MAX_PAGE, SearchQuery, search_rows

__all__ = ["MAX_PAGE", "Catalog", "Lab", "check_lab_name"]


# The most robot or human time one stored version may add to the statistics (a century).
MAX_TIME_S = 100 * 365 * 24 * 3600.0


def _now() -> datetime:
    return datetime.now(UTC)


def _iso(when: datetime) -> str:
    """A UTC time as records show it: ISO-8601 with a Z suffix."""
    return when.isoformat().replace("+00:00", "Z")


class Catalog:
    """The metadata store over one SQLAlchemy engine (SQLite or PostgreSQL)."""

    def __init__(self, engine: Engine, *, token_cache_s: float = 5.0) -> None:
        """A catalog on engine; call migrate() before first use.

        Token lookups are remembered for token_cache_s seconds (every request of a push
        carries the token): a revoked token stops working within that time everywhere,
        at once in this process.
        """
        self.engine = engine
        self.tokens = Tokens(engine, cache_s=token_cache_s)
        self.stats_cache_s = 10.0
        self._stats: tuple[dict[str, Any], float] | None = None

    def migrate(self) -> str | None:
        """Create or upgrade the schema; the revision found before (None: a new database)."""
        return migrations.migrate(self.engine)

    @property
    def backend(self) -> str:
        """'sqlite' or 'postgresql'."""
        return self.engine.dialect.name

    # ------------------------------------------------------------------ labs and tokens
    def create_token(self, lab_name: str, *, label: str = "") -> str:
        """A new API token for lab_name (the lab is created if new); shown once, stored hashed."""
        return self.tokens.create(lab_name, label=label)

    def revoke_tokens(self, lab_name: str) -> int:
        """Revoke every token of a lab; how many were active."""
        return self.tokens.revoke(lab_name)

    def lab_for_token(self, token: str) -> Lab | None:
        """The lab a valid, unrevoked token belongs to; None otherwise."""
        return self.tokens.lab_for(token)

    # ------------------------------------------------------------------ uploads
    def open_upload(
        self, lab: Lab, model_id: str, manifest: tuple[FileEntry, ...]
    ) -> dict[str, Any]:
        """Start (or resume) the upload of model_id by lab: {upload_id, state, model_id}.

        The same model id pushed again with the same files is 'committed' (nothing to do);
        with different files it is a conflict: a model version is never overwritten. A
        version its lab deleted is pushed again like a new one, and restored at its commit.
        """
        listed = [e.to_dict() for e in manifest]
        for attempt in range(4):
            try:
                with db.write_transaction(self.engine) as conn:
                    return self._open_upload(conn, lab, model_id, listed)
            except IntegrityError:
                # Clients opening the same new model at once: the loser finds the winner's row.
                if attempt == 3:
                    raise RequestError(
                        f"model {model_id} is being opened by other requests; retry", status=503
                    ) from None
        raise AssertionError("unreachable")

    def _open_upload(
        self, conn: Connection, lab: Lab, model_id: str, listed: list[dict[str, Any]]
    ) -> dict[str, Any]:
        existing = conn.execute(
            select(versions.c.seq, versions.c.lab_id, versions.c.deleted_at).where(
                versions.c.model_id == model_id
            )
        ).first()
        if existing is not None:
            self._check_same_version(conn, existing, lab, model_id, listed)
            if existing.deleted_at is None:
                return {"upload_id": None, "state": "committed", "model_id": model_id}
        now = _now()
        row = conn.execute(
            select(uploads.c.id).where(uploads.c.lab_id == lab.id, uploads.c.model_id == model_id)
        ).first()
        if row is not None:
            conn.execute(
                update(uploads)
                .where(uploads.c.id == row.id)
                .values(manifest=listed, touched_at=now)
            )
            return {"upload_id": row.id, "state": "open", "model_id": model_id}
        upload_id = secrets.token_hex(16)
        conn.execute(
            uploads.insert().values(
                id=upload_id,
                lab_id=lab.id,
                model_id=model_id,
                manifest=listed,
                created_at=now,
                touched_at=now,
            )
        )
        return {"upload_id": upload_id, "state": "open", "model_id": model_id}

    def _check_same_version(
        self, conn: Connection, existing: Any, lab: Lab, model_id: str, listed: list[dict[str, Any]]
    ) -> None:
        """409 unless an already stored (or deleted) model_id is lab's, with the same files."""
        if existing.lab_id != lab.id:
            raise RequestError(f"model {model_id} was uploaded by another lab", status=409)
        if self._files_of(conn, existing.seq) != listed:
            gone = " (a version since deleted)" if existing.deleted_at is not None else ""
            raise RequestError(
                f"model {model_id} is already stored{gone} with other files; a model version "
                "is never overwritten (a re-scan gets a new id)",
                status=409,
            )

    def abandon_upload(self, upload_id: str) -> None:
        """Forget an upload (its model was refused): its files are then the collector's."""
        with db.write_transaction(self.engine) as conn:
            conn.execute(delete(uploads).where(uploads.c.id == upload_id))

    def get_upload(self, upload_id: str, lab: Lab) -> dict[str, Any]:
        """An open upload of lab: {upload_id, model_id, manifest (FileEntry tuple)}."""
        with self.engine.connect() as conn:
            row = conn.execute(select(uploads).where(uploads.c.id == upload_id)).mappings().first()
        if row is None or row["lab_id"] != lab.id:
            raise RequestError(f"no upload {upload_id[:40]!r} of lab {lab.name}", status=404)
        manifest = tuple(FileEntry(**e) for e in row["manifest"])
        return {"upload_id": row["id"], "model_id": row["model_id"], "manifest": manifest}

    def commit(
        self, lab: Lab, upload_id: str | None, info: VersionInfo, manifest: tuple[FileEntry, ...]
    ) -> dict[str, Any]:
        """Record a validated model as a new version, atomically; its record.

        A model that supersedes another becomes the next version of that object, which must
        belong to the same lab (403 otherwise); a model id that is already stored with the
        same files is returned as it is (idempotent).
        """
        listed = [e.to_dict() for e in manifest]
        size = sum(e.size_bytes for e in manifest)
        now = _now()
        for attempt in range(3):
            try:
                with db.write_transaction(self.engine) as conn:
                    seq, first = self._commit(conn, lab, info, listed, size, now)
                    if upload_id is not None:
                        conn.execute(delete(uploads).where(uploads.c.id == upload_id))
                self._stats = None
                break
            except IntegrityError:
                # Two commits raced for the same object version or model id: look again.
                if attempt == 2:
                    raise RequestError(
                        f"model {info.model_id} is being committed by other requests; retry",
                        status=503,
                    ) from None
        if first:
            # Everything in a new object's record is known here: no read-back on the hot path.
            return self._first_record(seq, lab, info, listed, size, now)
        return self.get_version_by_seq(seq)

    @classmethod
    def _first_record(
        cls,
        seq: int,
        lab: Lab,
        info: VersionInfo,
        listed: list[dict[str, Any]],
        size: int,
        now: datetime,
    ) -> dict[str, Any]:
        """get_version's record of a just-committed first version of a new object."""
        row = {
            "seq": seq,
            "model_id": info.model_id,
            "object_id": info.model_id,
            "version": 1,
            "lab": lab.name,
            "name": info.name,
            "robot": info.robot,
            "site": info.site,
            "scan_kind": info.scan_kind,
            "tags": list(info.tags),
            "description": info.description,
            "format_version": info.format_version,
            "created_at": info.created_at.astimezone(UTC),
            "uploaded_at": now,
            "robot_time_s": info.robot_time_s,
            "human_time_s": info.human_time_s,
            "crop_count": info.crop_count,
            "grasp_attempts": info.grasp_attempts,
            "grasp_successes": info.grasp_successes,
            "has_depth": info.has_depth,
            "file_count": len(listed),
            "size_bytes": size,
            "thumbnail_path": info.thumbnail_path,
            "is_latest": True,
            "summary": info.summary,
        }
        record = cls._record(row)
        record["files"] = sorted(listed, key=lambda e: str(e["path"]))
        record["versions"] = [
            {
                "model_id": info.model_id,
                "version": 1,
                "uploaded_at": record["uploaded_at"],
                "created_at": record["created_at"],
                "scan_kind": info.scan_kind,
                "grasp_attempts": info.grasp_attempts,
                "is_latest": True,
            }
        ]
        return record

    def _commit(
        self,
        conn: Connection,
        lab: Lab,
        info: VersionInfo,
        listed: list[dict[str, Any]],
        size: int,
        now: datetime,
    ) -> tuple[int, bool]:
        """(seq of the version, whether it is the first version of a new object)."""
        existing = conn.execute(
            select(
                versions.c.seq,
                versions.c.lab_id,
                versions.c.deleted_at,
                versions.c.object_id,
                versions.c.version,
            ).where(versions.c.model_id == info.model_id)
        ).first()
        if existing is not None:
            self._check_same_version(conn, existing, lab, info.model_id, listed)
            if existing.deleted_at is not None:
                self._restore(conn, existing)
            return int(existing.seq), False
        if info.supersedes is not None:
            previous = conn.execute(
                select(versions.c.object_id, versions.c.lab_id).where(
                    versions.c.model_id == info.supersedes
                )
            ).first()
            if previous is None:
                raise RequestError(
                    f"model {info.model_id} supersedes {info.supersedes}, which is not on this "
                    "server: push the earlier version first",
                    status=422,
                )
            owner = conn.execute(
                select(objects.c.lab_id, objects.c.version_count, objects.c.latest_seq)
                .where(objects.c.id == previous.object_id)
                .with_for_update()
            ).one()
            if owner.lab_id != lab.id:
                raise RequestError(
                    f"object {previous.object_id} belongs to another lab; lab {lab.name} cannot "
                    "add versions to it",
                    status=403,
                )
            object_id = previous.object_id
            version = int(owner.version_count) + 1
            old_latest = owner.latest_seq
        else:
            object_id, version, old_latest = info.model_id, 1, None
            conn.execute(
                objects.insert().values(
                    id=object_id, lab_id=lab.id, created_at=now, version_count=0, latest_seq=None
                )
            )
        seq = conn.execute(
            versions.insert()
            .values(
                model_id=info.model_id,
                object_id=object_id,
                version=version,
                lab_id=lab.id,
                name=info.name,
                robot=info.robot,
                site=info.site,
                scan_kind=info.scan_kind,
                tags=list(info.tags),
                description=info.description,
                format_version=info.format_version,
                created_at=info.created_at,
                uploaded_at=now,
                robot_time_s=info.robot_time_s,
                human_time_s=info.human_time_s,
                crop_count=info.crop_count,
                grasp_attempts=info.grasp_attempts,
                grasp_successes=info.grasp_successes,
                has_depth=info.has_depth,
                file_count=len(listed),
                size_bytes=size,
                thumbnail_path=info.thumbnail_path,
                summary=info.summary,
                is_latest=True,
            )
            .returning(versions.c.seq)
        ).scalar_one()
        # One multi-row INSERT, not executemany: on SQLite every executed step hands the GIL
        # back and forth while the single write lock is held.
        conn.execute(files.insert().values([{"version_seq": seq, **e} for e in listed]))
        if old_latest is not None:
            conn.execute(
                update(versions).where(versions.c.seq == old_latest).values(is_latest=False)
            )
            conn.execute(delete(terms).where(terms.c.version_seq == old_latest))
        self._index_terms(conn, seq, info.terms, now)
        conn.execute(
            update(objects)
            .where(objects.c.id == object_id)
            .values(version_count=version, latest_seq=seq)
        )
        return int(seq), old_latest is None

    def _restore(self, conn: Connection, version: Any) -> None:
        """Undelete a version pushed again by its lab; latest again if no newer one is live."""
        conn.execute(update(versions).where(versions.c.seq == version.seq).values(deleted_at=None))
        latest_seq = conn.execute(
            select(objects.c.latest_seq).where(objects.c.id == version.object_id).with_for_update()
        ).scalar()
        latest_version = None
        if latest_seq is not None:
            latest_version = conn.execute(
                select(versions.c.version).where(versions.c.seq == latest_seq)
            ).scalar()
        if latest_version is not None and latest_version > version.version:
            return
        if latest_seq is not None:
            conn.execute(
                update(versions).where(versions.c.seq == latest_seq).values(is_latest=False)
            )
            conn.execute(delete(terms).where(terms.c.version_seq == latest_seq))
        row = conn.execute(
            select(versions.c.name, versions.c.tags, versions.c.uploaded_at).where(
                versions.c.seq == version.seq
            )
        ).one()
        conn.execute(update(versions).where(versions.c.seq == version.seq).values(is_latest=True))
        self._index_terms(
            conn, version.seq, terms_of(row.name, *row.tags)[:MAX_TERMS], row.uploaded_at
        )
        conn.execute(
            update(objects).where(objects.c.id == version.object_id).values(latest_seq=version.seq)
        )

    @staticmethod
    def _index_terms(conn: Connection, seq: int, words: list[str], uploaded_at: datetime) -> None:
        if words:
            conn.execute(
                terms.insert().values(
                    [{"term": w, "version_seq": seq, "uploaded_at": uploaded_at} for w in words]
                )
            )

    @staticmethod
    def _files_of(conn: Connection, seq: int) -> list[dict[str, Any]]:
        rows = conn.execute(
            select(files.c.path, files.c.sha256, files.c.size_bytes).where(
                files.c.version_seq == seq
            )
        ).mappings()
        # Sorted here, not by ORDER BY: a database's collation may order paths otherwise.
        return sorted((dict(r) for r in rows), key=lambda e: str(e["path"]))

    # ------------------------------------------------------------------ reading
    _COLUMNS = (
        versions.c.seq,
        versions.c.model_id,
        versions.c.object_id,
        versions.c.version,
        labs.c.name.label("lab"),
        versions.c.name,
        versions.c.robot,
        versions.c.site,
        versions.c.scan_kind,
        versions.c.tags,
        versions.c.description,
        versions.c.format_version,
        versions.c.created_at,
        versions.c.uploaded_at,
        versions.c.robot_time_s,
        versions.c.human_time_s,
        versions.c.crop_count,
        versions.c.grasp_attempts,
        versions.c.grasp_successes,
        versions.c.has_depth,
        versions.c.file_count,
        versions.c.size_bytes,
        versions.c.thumbnail_path,
        versions.c.is_latest,
    )

    @staticmethod
    def _record(row: Mapping[Any, Any]) -> dict[str, Any]:
        out = dict(row)
        out["created_at"] = _iso(out["created_at"])
        out["uploaded_at"] = _iso(out["uploaded_at"])
        out["has_experiences"] = out["grasp_attempts"] > 0
        return out

    def get_version(self, model_id: str) -> dict[str, Any]:
        """A stored (not deleted) model version with its files, summary and its object's versions."""
        return self._get(versions.c.model_id == model_id, what=f"model {model_id[:64]!r}")

    def get_version_by_seq(self, seq: int) -> dict[str, Any]:
        """Like get_version, by the version's sequence number."""
        # Only reached for a seq just read from the catalog; a concurrent delete is a 404
        # that names the object's state, never the internal number.
        return self._get(versions.c.seq == seq, what="such version (it was just deleted)")

    def _get(self, where: Any, *, what: str) -> dict[str, Any]:
        with self.engine.connect() as conn:
            row = (
                conn.execute(
                    select(*self._COLUMNS, versions.c.summary)
                    .join(labs, labs.c.id == versions.c.lab_id)
                    .where(where, versions.c.deleted_at.is_(None))
                )
                .mappings()
                .first()
            )
            if row is None:
                raise RequestError(f"no {what} on this server", status=404)
            record = self._record(row)
            record["files"] = self._files_of(conn, row["seq"])
            record["versions"] = self._object_versions(conn, row["object_id"])
        return record

    def _object_versions(self, conn: Connection, object_id: str) -> list[dict[str, Any]]:
        rows = conn.execute(
            select(
                versions.c.model_id,
                versions.c.version,
                versions.c.uploaded_at,
                versions.c.created_at,
                versions.c.scan_kind,
                versions.c.grasp_attempts,
                versions.c.is_latest,
            )
            .where(versions.c.object_id == object_id, versions.c.deleted_at.is_(None))
            .order_by(versions.c.version.desc())
        ).mappings()
        return [
            {
                **dict(r),
                "uploaded_at": _iso(r["uploaded_at"]),
                "created_at": _iso(r["created_at"]),
            }
            for r in rows
        ]

    def latest_of_object(self, object_id: str) -> int:
        """The seq of an object's latest version (404 when the object has none)."""
        with self.engine.connect() as conn:
            seq = conn.execute(
                select(objects.c.latest_seq).where(objects.c.id == object_id)
            ).scalar()
        if seq is None:
            raise RequestError(f"no object {object_id[:64]!r} on this server", status=404)
        return int(seq)

    def latest_of_objects(self, object_ids: list[str]) -> dict[str, dict[str, Any]]:
        """Object id -> its latest version's list record, for the ids that have one."""
        if not object_ids:
            return {}
        with self.engine.connect() as conn:
            rows = conn.execute(
                select(*self._COLUMNS)
                .select_from(
                    objects.join(versions, versions.c.seq == objects.c.latest_seq).join(
                        labs, labs.c.id == versions.c.lab_id
                    )
                )
                .where(objects.c.id.in_(object_ids))
            ).mappings()
            return {r["object_id"]: self._record(r) for r in rows}

    def file_of(self, model_id: str, path: str) -> dict[str, Any]:
        """{path, sha256, size_bytes} of one file of a stored model."""
        with self.engine.connect() as conn:
            row = (
                conn.execute(
                    select(files.c.path, files.c.sha256, files.c.size_bytes)
                    .join(versions, versions.c.seq == files.c.version_seq)
                    .where(
                        versions.c.model_id == model_id,
                        versions.c.deleted_at.is_(None),
                        files.c.path == path,
                    )
                )
                .mappings()
                .first()
            )
        if row is None:
            raise RequestError(f"model {model_id[:64]!r} has no file {path[:200]!r}", status=404)
        return dict(row)

    def search(self, **filters: Any) -> dict[str, Any]:
        """The latest version of each object matching every word and filter (SearchQuery's
        fields), newest upload first; {items, next_cursor}: pass next_cursor for the next
        page (keyset pagination, so page 1000 costs what page 1 does)."""
        wanted = SearchQuery(**filters)
        with self.engine.connect() as conn:
            rows, next_cursor = search_rows(conn, self._COLUMNS, wanted)
        return {"items": [self._record(r) for r in rows], "next_cursor": next_cursor}

    def analyze(self) -> None:
        """Refresh the database's planner statistics (sampled: seconds even at 10^6 objects)."""
        with self.engine.connect() as conn:
            if self.backend == "sqlite":
                conn.exec_driver_sql("PRAGMA analysis_limit=1000")
                conn.exec_driver_sql("ANALYZE")
            else:
                conn.exec_driver_sql("ANALYZE labs, objects, versions, terms")
            conn.commit()

    def latest_since(self, seq: int, *, limit: int = 1000) -> list[tuple[int, str]]:
        """(seq, object id) of latest, undeleted versions above seq, oldest first (cheap)."""
        with self.engine.connect() as conn:
            rows = conn.execute(
                select(versions.c.seq, versions.c.object_id)
                .where(
                    versions.c.seq > seq,
                    versions.c.is_latest.is_(True),
                    versions.c.deleted_at.is_(None),
                )
                .order_by(versions.c.seq)
                .limit(limit)
            )
            return [(int(r.seq), str(r.object_id)) for r in rows]

    def index_rows(self, seqs: list[int]) -> list[dict[str, Any]]:
        """What an index needs of these versions: seq, model and object id, name, summary."""
        if not seqs:
            return []
        with self.engine.connect() as conn:
            rows = conn.execute(
                select(
                    versions.c.seq,
                    versions.c.model_id,
                    versions.c.object_id,
                    versions.c.name,
                    versions.c.summary,
                )
                .where(versions.c.seq.in_(seqs))
                .order_by(versions.c.seq)
            ).mappings()
            return [dict(r) for r in rows]

    def stats(self) -> dict[str, Any]:
        """Objects, versions, labs that uploaded, robot and human time contributed, bytes stored.

        Sums over every version, so the answer is kept for stats_cache_s seconds (every
        website list page shows it); this process's own commits and deletes refresh it.
        """
        cached = self._stats
        if cached is not None and cached[1] > time.monotonic():
            return dict(cached[0])
        fresh = self._compute_stats()
        self._stats = (fresh, time.monotonic() + self.stats_cache_s)
        return dict(fresh)

    def _compute_stats(self) -> dict[str, Any]:
        live = versions.c.deleted_at.is_(None)

        def capped(column: Any) -> Any:
            # The format bounds each phase's time; a row stored before it did cannot
            # overflow the sum either (PostgreSQL raises on a float sum's overflow).
            return func.coalesce(
                func.sum(case((column > MAX_TIME_S, MAX_TIME_S), else_=column)), 0.0
            )

        with self.engine.connect() as conn:
            row = conn.execute(
                select(
                    func.count(),
                    capped(versions.c.robot_time_s),
                    capped(versions.c.human_time_s),
                    func.coalesce(func.sum(versions.c.size_bytes), 0),
                    func.count(func.distinct(versions.c.lab_id)),
                ).where(live)
            ).one()
            n_objects = conn.execute(
                select(func.count()).select_from(objects).where(objects.c.latest_seq.is_not(None))
            ).scalar_one()
        return {
            "objects": int(n_objects),
            "versions": int(row[0]),
            "labs": int(row[4]),
            "robot_time_s": float(row[1]),
            "human_time_s": float(row[2]),
            "size_bytes": int(row[3]),
        }

    # ------------------------------------------------------------------ deleting
    def delete_version(self, lab: Lab, model_id: str) -> dict[str, Any]:
        """Hide a version of lab's (403 for another lab's); the object's previous version becomes latest."""
        with db.write_transaction(self.engine) as conn:
            row = conn.execute(
                select(
                    versions.c.seq, versions.c.lab_id, versions.c.object_id, versions.c.is_latest
                ).where(versions.c.model_id == model_id, versions.c.deleted_at.is_(None))
            ).first()
            if row is None:
                raise RequestError(f"no model {model_id[:64]!r} on this server", status=404)
            if row.lab_id != lab.id:
                raise RequestError(
                    f"model {model_id} belongs to another lab; lab {lab.name} cannot delete it",
                    status=403,
                )
            now = _now()
            conn.execute(
                update(versions)
                .where(versions.c.seq == row.seq)
                .values(deleted_at=now, is_latest=False)
            )
            conn.execute(delete(terms).where(terms.c.version_seq == row.seq))
            if row.is_latest:
                previous = conn.execute(
                    select(versions.c.seq, versions.c.name, versions.c.tags, versions.c.uploaded_at)
                    .where(versions.c.object_id == row.object_id, versions.c.deleted_at.is_(None))
                    .order_by(versions.c.version.desc())
                    .limit(1)
                ).first()
                latest = None if previous is None else previous.seq
                if previous is not None:
                    conn.execute(
                        update(versions)
                        .where(versions.c.seq == previous.seq)
                        .values(is_latest=True)
                    )
                    self._index_terms(
                        conn,
                        previous.seq,
                        terms_of(previous.name, *previous.tags)[:MAX_TERMS],
                        previous.uploaded_at,
                    )
                conn.execute(
                    update(objects).where(objects.c.id == row.object_id).values(latest_seq=latest)
                )
        self._stats = None
        return {"model_id": model_id, "deleted": True}
