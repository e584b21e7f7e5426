"""Alembic's environment for moc's revisions: the connection and its lock come from moc.

moc.server.migrations.migrate hands Alembic a connection in a transaction that holds the
migration lock. The alembic command line (for writing a revision, see docs/server.md)
names a database with `-x url=...` and runs under the same lock.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy.engine import Connection

from moc.server import db
from moc.server.migrations import include_name, locked_connection


def run(connection: Connection) -> None:
    """Run the migrations Alembic was asked for on connection (already in a transaction)."""
    context.configure(
        connection=connection,
        target_metadata=db.metadata,
        include_name=include_name,
        # ALTER TABLE on SQLite is limited: autogenerate writes copy-and-move batches there.
        render_as_batch=connection.dialect.name == "sqlite",
    )
    with context.begin_transaction():
        context.run_migrations()


def run_from_command_line() -> None:
    """The alembic command line's run: the database from -x url=..., under the lock."""
    if context.is_offline_mode():
        raise db.DatabaseError("moc's revisions inspect the database: --sql is not supported")
    url = context.get_x_argument(as_dictionary=True).get("url")
    if not url:
        raise db.DatabaseError("no database: pass -x url=sqlite:///... or -x url=postgresql://...")
    engine = db.make_engine(url)
    try:
        with locked_connection(engine) as connection:
            run(connection)
    finally:
        engine.dispose()


_given: Connection | None = context.config.attributes.get("connection")
if _given is not None:
    run(_given)
else:
    run_from_command_line()
