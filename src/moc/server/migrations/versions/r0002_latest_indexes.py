"""Lab and robot indexes over latest versions: the hand-written schema 2.

A lab's (or robot's) latest versions, newest first, as one index range: the search
planner drives a filtered search from it (schema 1's indexes made it skip older versions).
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels: str | None = None
depends_on: str | None = None

_KEYS = {"lab": "lab_id", "robot": "robot"}


def upgrade() -> None:
    """Replace the (key, uploaded_at, seq) indexes by (key, is_latest, uploaded_at, seq)."""
    for name, key in _KEYS.items():
        op.drop_index(f"ix_versions_{name}_uploaded", table_name="versions")
        op.create_index(
            f"ix_versions_{name}_latest", "versions", [key, "is_latest", "uploaded_at", "seq"]
        )


def downgrade() -> None:
    """Put schema 1's indexes back."""
    for name, key in _KEYS.items():
        op.drop_index(f"ix_versions_{name}_latest", table_name="versions")
        op.create_index(f"ix_versions_{name}_uploaded", "versions", [key, "uploaded_at", "seq"])
