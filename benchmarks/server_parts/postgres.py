"""The benchmark's own PostgreSQL databases: created and dropped by name, never another."""

from __future__ import annotations

from typing import Any

PG_ADMIN_URL = "postgresql://postgres@127.0.0.1:5432/test"
PG_DATABASES = {
    "search": "moc_bench_search",
    "ingest": "moc_bench_ingest",
    "photo": "moc_bench_photo",
    "hostile": "moc_bench_hostile",
}


def postgres_facts(admin_url: str) -> dict[str, Any]:
    """The server's version and settings, or the error connecting to it."""
    facts: dict[str, Any] = {}
    try:
        import psycopg

        with psycopg.connect(admin_url, connect_timeout=5) as conn:
            row = conn.execute("SELECT version()").fetchone()
            facts["postgresql"] = row[0] if row else None
            facts["postgresql_settings"] = {
                name: conn.execute(f"SHOW {name}").fetchone()[0]  # type: ignore[index]
                for name in ("shared_buffers", "work_mem", "autovacuum", "max_connections")
            }
    except Exception as exc:  # reported, not fatal: PostgreSQL parts are then skipped
        facts["postgresql_error"] = str(exc).splitlines()[0]
    return facts


def pg_url_for(admin_url: str, database: str) -> str:
    """The admin URL with its database replaced."""
    base = admin_url.rsplit("/", 1)[0]
    return f"{base}/{database}"


def pg_recreate(admin_url: str, database: str) -> str:
    """Drop (if there) and create one of the benchmark's own databases; its URL."""
    import psycopg

    if database not in PG_DATABASES.values():
        raise ValueError(f"refusing to recreate {database!r}: not a benchmark database")
    with psycopg.connect(admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')
        conn.execute(f'CREATE DATABASE "{database}"')
    return pg_url_for(admin_url, database)


def pg_drop(admin_url: str, database: str) -> None:
    """Drop one of the benchmark's own databases."""
    import psycopg

    if database not in PG_DATABASES.values():
        raise ValueError(f"refusing to drop {database!r}: not a benchmark database")
    with psycopg.connect(admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')
