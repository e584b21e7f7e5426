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


class ProposalError(MocError):
    """Object proposals could not give the single object a caller asked for."""


class NoObjectError(ProposalError):
    """No object was found on the table in the image."""


class ObjectTouchesBorderError(ProposalError):
    """The object's box touches the image border, so it may be cut off; `sides` says where."""

    def __init__(self, message: str, *, sides: tuple[str, ...] = (), box: object = None) -> None:
        super().__init__(message)
        self.sides = sides  # subset of ("left", "top", "right", "bottom")
        self.box = box  # the moc.model.BoundingBox that touches the border


class MultipleObjectsError(ProposalError):
    """More than one object was found where exactly one was expected; `boxes` lists them."""

    def __init__(self, message: str, *, boxes: tuple[object, ...] = ()) -> None:
        super().__init__(message)
        self.boxes = boxes  # moc.model.BoundingBox per object, largest first


class LocalizationError(MocError):
    """A registered object could not be found in the image (absent, occluded or out of view)."""


class NoGraspError(MocError):
    """No grasp of the gripper fits the object (too wide for every finger setting)."""


class DataError(MocError, ValueError):
    """Data met at run time cannot be used (an image too small for a crop, a detector with
    no objects): no setting is wrong, the data is; the message says what it lacks."""


class NotFoundError(MocError):
    """The robot looked for an object where it was put and did not find it."""
