"""The moc error tree: every error moc raises on purpose derives from MocError."""

from __future__ import annotations


class MocError(Exception):
    """Root of every error moc raises on purpose."""


class ConfigError(MocError, ValueError):
    """A setting, argument or name is invalid; the message lists the valid choices."""


class UnreachableError(MocError):
    """The arm cannot reach a requested hand pose (never silently clamped)."""


class CollisionError(MocError):
    """A planned motion would hit something it must not touch."""


class AssetError(MocError):
    """An asset file (mesh, texture, YCB object) is missing or unreadable."""


class ModelFormatError(MocError):
    """An object-model folder is invalid; the message names the file and the field."""


class BackendError(MocError):
    """A robot backend is unavailable (for example MuJoCo is not installed)."""
