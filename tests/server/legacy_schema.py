"""Databases as the hand-written migrations of moc before Alembic left them (versions 1-3).

The DDL is what those mocs emitted (SQLAlchemy's CREATE statements of their tables, then
their migration steps), frozen here; the rows are written through today's tables, whose
column types (UtcDateTime, JsonText) those mocs used too.
"""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, select, text

from moc.server import db

_SCHEMA_1 = """
CREATE TABLE labs (id {serial} NOT NULL, name VARCHAR(64) NOT NULL, created_at {ts} NOT NULL,
  PRIMARY KEY (id), UNIQUE (name));
CREATE TABLE schema_migrations (version {serial} NOT NULL, description VARCHAR(200) NOT NULL,
  applied_at {ts} NOT NULL, PRIMARY KEY (version));
CREATE TABLE objects (id VARCHAR(64) NOT NULL, lab_id INTEGER NOT NULL,
  created_at {ts} NOT NULL, version_count INTEGER NOT NULL, latest_seq BIGINT,
  PRIMARY KEY (id), FOREIGN KEY(lab_id) REFERENCES labs (id));
CREATE TABLE tokens (id {serial} NOT NULL, lab_id INTEGER NOT NULL,
  token_sha256 VARCHAR(64) NOT NULL, label VARCHAR(200) NOT NULL, created_at {ts} NOT NULL,
  revoked_at {ts}, PRIMARY KEY (id), FOREIGN KEY(lab_id) REFERENCES labs (id),
  UNIQUE (token_sha256));
CREATE TABLE uploads (id VARCHAR(32) NOT NULL, lab_id INTEGER NOT NULL,
  model_id VARCHAR(64) NOT NULL, manifest TEXT NOT NULL, created_at {ts} NOT NULL,
  committed_seq INTEGER, PRIMARY KEY (id),
  CONSTRAINT uq_uploads_lab_model UNIQUE (lab_id, model_id),
  FOREIGN KEY(lab_id) REFERENCES labs (id));
CREATE TABLE versions (seq {serial} NOT NULL, model_id VARCHAR(64) NOT NULL,
  object_id VARCHAR(64) NOT NULL, version INTEGER NOT NULL, lab_id INTEGER NOT NULL,
  name VARCHAR(200) NOT NULL, robot VARCHAR(200) NOT NULL, site VARCHAR(200) NOT NULL,
  scan_kind VARCHAR(16) NOT NULL, tags TEXT NOT NULL, description TEXT NOT NULL,
  format_version VARCHAR(16) NOT NULL, created_at {ts} NOT NULL, uploaded_at {ts} NOT NULL,
  robot_time_s FLOAT NOT NULL, human_time_s FLOAT NOT NULL, crop_count INTEGER NOT NULL,
  grasp_attempts INTEGER NOT NULL, grasp_successes INTEGER NOT NULL,
  has_depth BOOLEAN NOT NULL, file_count INTEGER NOT NULL, size_bytes BIGINT NOT NULL,
  thumbnail_path VARCHAR(255), summary TEXT NOT NULL, is_latest BOOLEAN NOT NULL,
  deleted_at {ts}, PRIMARY KEY (seq),
  CONSTRAINT uq_versions_object_version UNIQUE (object_id, version), UNIQUE (model_id),
  FOREIGN KEY(object_id) REFERENCES objects (id), FOREIGN KEY(lab_id) REFERENCES labs (id));
CREATE INDEX ix_versions_lab_uploaded ON versions (lab_id, uploaded_at, seq);
CREATE INDEX ix_versions_latest_uploaded ON versions (is_latest, uploaded_at, seq);
CREATE INDEX ix_versions_object ON versions (object_id, version);
CREATE INDEX ix_versions_robot_uploaded ON versions (robot, uploaded_at, seq);
CREATE TABLE files (version_seq INTEGER NOT NULL, path VARCHAR(255) NOT NULL,
  sha256 VARCHAR(64) NOT NULL, size_bytes BIGINT NOT NULL, PRIMARY KEY (version_seq, path),
  FOREIGN KEY(version_seq) REFERENCES versions (seq));
CREATE TABLE terms (term VARCHAR(64) NOT NULL, version_seq INTEGER NOT NULL,
  uploaded_at {ts} NOT NULL, PRIMARY KEY (term, version_seq),
  FOREIGN KEY(version_seq) REFERENCES versions (seq));
CREATE INDEX ix_terms_term_uploaded ON terms (term, uploaded_at, version_seq);
"""
_SCHEMA_2 = """
DROP INDEX IF EXISTS ix_versions_lab_uploaded;
CREATE INDEX IF NOT EXISTS ix_versions_lab_latest ON versions (lab_id, is_latest, uploaded_at, seq);
DROP INDEX IF EXISTS ix_versions_robot_uploaded;
CREATE INDEX IF NOT EXISTS ix_versions_robot_latest ON versions
  (robot, is_latest, uploaded_at, seq);
"""
_SCHEMA_3 = """
ALTER TABLE uploads ADD COLUMN touched_at {ts};
CREATE INDEX IF NOT EXISTS ix_files_sha256 ON files (sha256);
"""
_STEPS = {
    1: (_SCHEMA_1, "labs, tokens, objects, versions, files, terms, uploads"),
    2: (_SCHEMA_2, "lab and robot indexes over latest versions"),
    3: (_SCHEMA_3, "uploads.touched_at and a files index by sha256, for the garbage collector"),
}
TOKEN = "moc_legacy-token"
MODEL_ID = "00000000-0000-4000-8000-000000000001"
_T0 = datetime(2025, 3, 1, 12, 30, tzinfo=UTC)


def build(engine: Engine, version: int) -> None:
    """Give the empty database of engine the schema moc's hand-written migrations 1..version made."""
    postgres = engine.dialect.name == "postgresql"
    types = {
        "serial": "SERIAL" if postgres else "INTEGER",
        "ts": "TIMESTAMP WITH TIME ZONE" if postgres else "DATETIME",
    }
    with db.write_transaction(engine) as conn:
        for step in range(1, version + 1):
            ddl, description = _STEPS[step]
            for statement in ddl.format(**types).split(";"):
                if statement.strip():
                    conn.exec_driver_sql(statement)
            conn.execute(
                text(
                    "INSERT INTO schema_migrations (version, description, applied_at) "
                    "VALUES (:version, :description, CURRENT_TIMESTAMP)"
                ),
                {"version": step, "description": description},
            )


def fill(engine: Engine, version: int) -> dict[str, list[dict[str, Any]]]:
    """Write one row of each table as moc did at version; the rows as written.

    Serial keys are left to the database (as moc did), so the first ones are 1.
    """
    rows: dict[str, list[dict[str, Any]]] = {
        "labs": [{"name": "old-lab", "created_at": _T0}],
        "tokens": [
            {
                "lab_id": 1,
                "token_sha256": hashlib.sha256(TOKEN.encode()).hexdigest(),
                "label": "from before Alembic",
                "created_at": _T0,
                "revoked_at": None,
            }
        ],
        "objects": [
            {"id": MODEL_ID, "lab_id": 1, "created_at": _T0, "version_count": 1, "latest_seq": 1}
        ],
        "versions": [_version_row()],
        "files": [{"version_seq": 1, "path": "model.yaml", "sha256": "ab" * 32, "size_bytes": 9}],
        "terms": [{"term": "mug", "version_seq": 1, "uploaded_at": _T0}],
        "uploads": [
            {
                "id": "u" * 32,
                "lab_id": 1,
                "model_id": MODEL_ID,
                "manifest": [{"path": "model.yaml", "sha256": "ab" * 32, "size_bytes": 9}],
                "created_at": _T0,
                "committed_seq": 1,
            }
            | ({"touched_at": _T0} if version >= 3 else {})
        ],
    }
    with db.write_transaction(engine) as conn:
        for name, table_rows in rows.items():
            conn.execute(db.metadata.tables[name].insert(), table_rows)
    return rows


def read(engine: Engine, rows: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """The columns of rows as the database of engine has them now."""
    found: dict[str, list[dict[str, Any]]] = {}
    with engine.connect() as conn:
        for name, table_rows in rows.items():
            table = db.metadata.tables[name]
            columns = [table.c[c] for c in table_rows[0]]
            result = conn.execute(select(*columns).order_by(*table.primary_key.columns))
            found[name] = [dict(r) for r in result.mappings()]
    return found


def _version_row() -> dict[str, Any]:
    return {
        "model_id": MODEL_ID,
        "object_id": MODEL_ID,
        "version": 1,
        "lab_id": 1,
        "name": "red mug",
        "robot": "baxter-1",
        "site": "old-site",
        "scan_kind": "basic",
        "tags": ["mug"],
        "description": "",
        "format_version": "1.2",
        "created_at": _T0,
        "uploaded_at": _T0,
        "robot_time_s": 61.5,
        "human_time_s": 0.0,
        "crop_count": 3,
        "grasp_attempts": 2,
        "grasp_successes": 1,
        "has_depth": True,
        "file_count": 1,
        "size_bytes": 9,
        "thumbnail_path": None,
        "summary": {"crops": 3},
        "is_latest": True,
        "deleted_at": None,
    }
