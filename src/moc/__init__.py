"""moc: robots acquire object experiences at scale and share them."""

from moc.errors import MocError

__all__ = ["MocError", "__version__"]
__version__ = "0.1.0"
