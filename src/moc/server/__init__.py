"""The object database server: blob storage (moc.server.blobs) and the web app (moc.server.app).

The app needs the `server` extra (FastAPI); importing this package alone does not.
"""

from moc.server.blobs import (
    BlobStore,
    ChecksumMismatchError,
    StorageError,
    UploadTooLargeError,
)

__all__ = ["BlobStore", "ChecksumMismatchError", "StorageError", "UploadTooLargeError"]
