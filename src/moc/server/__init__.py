"""The object database server: content-addressed blob storage (more to come: API, website)."""

from moc.server.blobs import (
    BlobStore,
    ChecksumMismatchError,
    StorageError,
    UploadTooLargeError,
)

__all__ = ["BlobStore", "ChecksumMismatchError", "StorageError", "UploadTooLargeError"]
