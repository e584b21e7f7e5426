"""moc's schema revisions, oldest first (Alembic loads them by file; none is imported)."""
