"""The catalog: labs and tokens, uploads, object versions, search and statistics (SQL).

Every write is one transaction, so a model is either fully recorded (version, files,
search terms, the object's latest pointer) or not at all. Records are plain JSON-ready
dicts.
"""

from __future__ import annotations

import base64
import hashlib
import re
import secrets
import time
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, and_, delete, exists, func, or_, select, update
from sqlalchemy.engine import Connection
from sqlalchemy.exc import IntegrityError

from moc.errors import ConfigError
from moc.server import db
from moc.server.db import files, labs, objects, terms, tokens, uploads, versions
from moc.server.ingest import FileEntry, RequestError, VersionInfo, terms_of

LAB_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
TOKEN_PREFIX = "moc_"
MAX_PAGE = 200
MAX_QUERY_WORDS = 16
PLAN_CAP = 20_000  # rows counted per candidate index when planning a search
SORTABLE_FILTERS = ("lab", "robot", "scan_kind", "has_experiences", "since", "until")


@dataclass(frozen=True, kw_only=True)
class Lab:
    """A lab that owns models, as identified by one of its tokens."""

    id: int
    name: str


def _now() -> datetime:
    return datetime.now(UTC)


def _iso(when: datetime) -> str:
    """A UTC time as records show it: ISO-8601 with a Z suffix."""
    return when.isoformat().replace("+00:00", "Z")


def _token_digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def check_lab_name(name: str) -> str:
    """name if it is a valid lab name (letters, digits, '.', '_', '-'; up to 64)."""
    if not isinstance(name, str) or not LAB_NAME.match(name):
        raise ConfigError(
            f"lab name must be 1-64 letters, digits, '.', '_' or '-' starting with a letter or "
            f"digit, got {name!r:.80}"
        )
    return name


def _encode_cursor(uploaded_at: datetime, seq: int) -> str:
    raw = f"{uploaded_at.astimezone(UTC).isoformat()}|{seq}".encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _decode_cursor(cursor: str) -> tuple[datetime, int]:
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        when, seq = raw.split("|")
        stamp = datetime.fromisoformat(when)
        if stamp.tzinfo is None:
            raise ValueError("naive")
        return stamp, int(seq)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RequestError(f"cursor {cursor[:40]!r} is not one this server gave out") from exc


class Catalog:
    """The metadata store over one SQLAlchemy engine (SQLite or PostgreSQL)."""

    def __init__(self, engine: Engine, *, token_cache_s: float = 5.0) -> None:
        """A catalog on engine; call migrate() before first use.

        Token lookups are remembered for token_cache_s seconds (every request of a push
        carries the token): a revoked token stops working within that time everywhere,
        at once in this process.
        """
        self.engine = engine
        self.token_cache_s = token_cache_s
        self._tokens: dict[str, tuple[Lab, float]] = {}
        self.stats_cache_s = 10.0
        self._stats: tuple[dict[str, Any], float] | None = None

    def migrate(self) -> int:
        """Create or upgrade the schema; the version found before."""
        return db.migrate(self.engine)

    @property
    def backend(self) -> str:
        """'sqlite' or 'postgresql'."""
        return self.engine.dialect.name

    # ------------------------------------------------------------------ labs and tokens
    def create_token(self, lab_name: str, *, label: str = "") -> str:
        """A new API token for lab_name (the lab is created if new); shown once, stored hashed."""
        name = check_lab_name(lab_name)
        token = TOKEN_PREFIX + secrets.token_urlsafe(32)
        with db.write_transaction(self.engine) as conn:
            lab_id = conn.execute(select(labs.c.id).where(labs.c.name == name)).scalar()
            if lab_id is None:
                lab_id = conn.execute(
                    labs.insert().values(name=name, created_at=_now()).returning(labs.c.id)
                ).scalar_one()
            conn.execute(
                tokens.insert().values(
                    lab_id=lab_id,
                    token_sha256=_token_digest(token),
                    label=label[:200],
                    created_at=_now(),
                )
            )
        return token

    def revoke_tokens(self, lab_name: str) -> int:
        """Revoke every token of a lab; how many were active."""
        with db.write_transaction(self.engine) as conn:
            lab_id = conn.execute(select(labs.c.id).where(labs.c.name == lab_name)).scalar()
            if lab_id is None:
                raise ConfigError(f"no lab named {lab_name!r}")
            result = conn.execute(
                update(tokens)
                .where(tokens.c.lab_id == lab_id, tokens.c.revoked_at.is_(None))
                .values(revoked_at=_now())
            )
            self._tokens.clear()
            return int(result.rowcount)

    def lab_for_token(self, token: str) -> Lab | None:
        """The lab a valid, unrevoked token belongs to; None otherwise."""
        if not token.startswith(TOKEN_PREFIX) or len(token) > 200:
            return None
        digest = _token_digest(token)
        now = time.monotonic()
        cached = self._tokens.get(digest)
        if cached is not None and cached[1] > now:
            return cached[0]
        with self.engine.connect() as conn:
            row = conn.execute(
                select(labs.c.id, labs.c.name)
                .join(tokens, tokens.c.lab_id == labs.c.id)
                .where(tokens.c.token_sha256 == digest, tokens.c.revoked_at.is_(None))
            ).first()
        if row is None:
            return None
        lab = Lab(id=row.id, name=row.name)
        if len(self._tokens) > 10_000:
            self._tokens.clear()
        self._tokens[digest] = (lab, now + self.token_cache_s)
        return lab

    # ------------------------------------------------------------------ uploads
    def open_upload(
        self, lab: Lab, model_id: str, manifest: tuple[FileEntry, ...]
    ) -> dict[str, Any]:
        """Start (or resume) the upload of model_id by lab: {upload_id, state, model_id}.

        The same model id pushed again with the same files is 'committed' (nothing to do);
        with different files it is a conflict: a model version is never overwritten.
        """
        listed = [e.to_dict() for e in manifest]
        with db.write_transaction(self.engine) as conn:
            existing = conn.execute(
                select(versions.c.seq, versions.c.lab_id).where(versions.c.model_id == model_id)
            ).first()
            if existing is not None:
                if existing.lab_id != lab.id:
                    raise RequestError(f"model {model_id} was uploaded by another lab", status=409)
                if self._files_of(conn, existing.seq) != listed:
                    raise RequestError(
                        f"model {model_id} is already stored with other files; a model version "
                        "is never overwritten (a re-scan gets a new id)",
                        status=409,
                    )
                return {"upload_id": None, "state": "committed", "model_id": model_id}
            row = conn.execute(
                select(uploads.c.id).where(
                    uploads.c.lab_id == lab.id, uploads.c.model_id == model_id
                )
            ).first()
            if row is not None:
                conn.execute(update(uploads).where(uploads.c.id == row.id).values(manifest=listed))
                return {"upload_id": row.id, "state": "open", "model_id": model_id}
            upload_id = secrets.token_hex(16)
            conn.execute(
                uploads.insert().values(
                    id=upload_id,
                    lab_id=lab.id,
                    model_id=model_id,
                    manifest=listed,
                    created_at=_now(),
                )
            )
        return {"upload_id": upload_id, "state": "open", "model_id": model_id}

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
                    raise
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
            select(versions.c.seq, versions.c.lab_id).where(versions.c.model_id == info.model_id)
        ).first()
        if existing is not None:
            if existing.lab_id != lab.id or self._files_of(conn, existing.seq) != listed:
                raise RequestError(
                    f"model {info.model_id} is already stored with other files or by another "
                    "lab; a model version is never overwritten",
                    status=409,
                )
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
        return self._get(versions.c.seq == seq, what=f"version #{seq}")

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

    def search(
        self,
        *,
        query: str = "",
        lab: str | None = None,
        robot: str | None = None,
        scan_kind: str | None = None,
        has_experiences: bool | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: int = 20,
        cursor: str | None = None,
    ) -> dict[str, Any]:
        """The latest version of each object matching every word of query and every filter.

        Newest upload first; {items, next_cursor}: pass next_cursor for the next page (keyset
        pagination, so page 1000 costs what page 1 does).
        """
        if not 1 <= limit <= MAX_PAGE:
            raise RequestError(f"limit must be 1..{MAX_PAGE}, got {limit}")
        words = terms_of(query)
        if len(words) > MAX_QUERY_WORDS:
            raise RequestError(
                f"a query may have at most {MAX_QUERY_WORDS} words, got {len(words)}"
            )
        with self.engine.connect() as conn:
            lab_id = None
            if lab is not None:
                lab_id = conn.execute(select(labs.c.id).where(labs.c.name == lab)).scalar()
                if lab_id is None:
                    return {"items": [], "next_cursor": None}
            stmt, key_time, key_seq = self._plan(conn, words, lab_id, robot)
            stmt = stmt.where(versions.c.is_latest.is_(True), versions.c.deleted_at.is_(None))
            if lab_id is not None:
                stmt = stmt.where(versions.c.lab_id == lab_id)
            if robot is not None:
                stmt = stmt.where(versions.c.robot == robot)
            if scan_kind is not None:
                stmt = stmt.where(versions.c.scan_kind == scan_kind)
            if has_experiences is not None:
                stmt = stmt.where(
                    versions.c.grasp_attempts > 0
                    if has_experiences
                    else versions.c.grasp_attempts == 0
                )
            if since is not None:
                stmt = stmt.where(key_time >= since)
            if until is not None:
                stmt = stmt.where(key_time < until)
            if cursor:
                at, seq = _decode_cursor(cursor)
                stmt = stmt.where(or_(key_time < at, and_(key_time == at, key_seq < seq)))
            stmt = stmt.order_by(key_time.desc(), key_seq.desc()).limit(limit + 1)
            rows = list(conn.execute(stmt).mappings())
        items = [self._record(r) for r in rows[:limit]]
        next_cursor = None
        if len(rows) > limit:
            last = rows[limit - 1]
            next_cursor = _encode_cursor(last["uploaded_at"], int(last["seq"]))
        return {"items": items, "next_cursor": next_cursor}

    def _plan(
        self, conn: Connection, words: list[str], lab_id: int | None, robot: str | None
    ) -> tuple[Any, Any, Any]:
        """The search's driving index: the rarest of its words, its lab and its robot.

        Each candidate's rows are counted up to PLAN_CAP on its own index; the smallest
        drives the walk newest-first (it already is in upload order) and every other
        condition is a check on the rows it yields. A page then reads about page-size rows
        divided by the other conditions' selectivity, never a common word's whole list.
        """
        counts: list[tuple[int, int, str]] = []  # (capped rows, order, candidate)
        for k, word in enumerate(words):
            inner = select(terms.c.version_seq).where(terms.c.term == word).limit(PLAN_CAP)
            counts.append((self._count(conn, inner), k, f"word:{word}"))
        if lab_id is not None:
            inner = (
                select(versions.c.seq)
                .where(versions.c.lab_id == lab_id, versions.c.is_latest.is_(True))
                .limit(PLAN_CAP)
            )
            counts.append((self._count(conn, inner), len(counts), "lab"))
        if robot is not None:
            inner = (
                select(versions.c.seq)
                .where(versions.c.robot == robot, versions.c.is_latest.is_(True))
                .limit(PLAN_CAP)
            )
            counts.append((self._count(conn, inner), len(counts), "robot"))
        driver = min(counts)[2] if counts else "latest"
        joined = versions.join(labs, labs.c.id == versions.c.lab_id)
        if driver.startswith("word:"):
            first = terms.alias("t0")
            stmt = select(*self._COLUMNS).select_from(
                first.join(versions, versions.c.seq == first.c.version_seq).join(
                    labs, labs.c.id == versions.c.lab_id
                )
            )
            stmt = stmt.where(first.c.term == driver[5:])
            probe_seq, key_time, key_seq = (
                first.c.version_seq,
                first.c.uploaded_at,
                first.c.version_seq,
            )
        else:
            stmt = select(*self._COLUMNS).select_from(joined)
            probe_seq, key_time, key_seq = versions.c.seq, versions.c.uploaded_at, versions.c.seq
        for word in words:
            if driver == f"word:{word}":
                continue
            other = terms.alias()
            stmt = stmt.where(
                exists().where(other.c.term == word, other.c.version_seq == probe_seq)
            )
        return stmt, key_time, key_seq

    @staticmethod
    def _count(conn: Connection, inner: Any) -> int:
        return int(conn.execute(select(func.count()).select_from(inner.subquery())).scalar_one())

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
        with self.engine.connect() as conn:
            row = conn.execute(
                select(
                    func.count(),
                    func.coalesce(func.sum(versions.c.robot_time_s), 0.0),
                    func.coalesce(func.sum(versions.c.human_time_s), 0.0),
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
                        terms_of(previous.name, *previous.tags),
                        previous.uploaded_at,
                    )
                conn.execute(
                    update(objects).where(objects.c.id == row.object_id).values(latest_seq=latest)
                )
        self._stats = None
        return {"model_id": model_id, "deleted": True}
