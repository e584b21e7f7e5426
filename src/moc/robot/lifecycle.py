"""Closing as a context manager: what robots and stations share for their lifecycle."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closes:
    """Mixin for a resource with close(): `with` closes it on exit, error or not."""

    def close(self) -> None:
        """Release the resource."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        """The resource itself."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """close()."""
        self.close()
