"""Labs and their API tokens: who may write, as identified by a token (stored hashed)."""

from __future__ import annotations

import hashlib
import re
import secrets
import time
from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import Engine, select, update

from moc.errors import ConfigError
from moc.server import db
from moc.server.db import labs, tokens

LAB_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
TOKEN_PREFIX = "moc_"


@dataclass(frozen=True, kw_only=True)
class Lab:
    """A lab that owns models, as identified by one of its tokens."""

    id: int
    name: str


def _now() -> datetime:
    return datetime.now(UTC)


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


class Tokens:
    """Lab tokens over one engine, with lookups remembered for cache_s seconds."""

    def __init__(self, engine: Engine, *, cache_s: float = 5.0) -> None:
        """Tokens in engine's database. Every request of a push carries the token, so a
        lookup is remembered for cache_s seconds: a revoked token stops working within that
        time everywhere, at once in this process."""
        self.engine = engine
        self.cache_s = cache_s
        self._cache: dict[str, tuple[Lab, float]] = {}

    def create(self, lab_name: str, *, label: str = "") -> str:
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

    def revoke(self, lab_name: str) -> int:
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
            self._cache.clear()
            return int(result.rowcount)

    def lab_for(self, token: str) -> Lab | None:
        """The lab a valid, unrevoked token belongs to; None otherwise."""
        if not token.startswith(TOKEN_PREFIX) or len(token) > 200:
            return None
        digest = _token_digest(token)
        now = time.monotonic()
        cached = self._cache.get(digest)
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
        if len(self._cache) > 10_000:
            self._cache.clear()
        self._cache[digest] = (lab, now + self.cache_s)
        return lab
