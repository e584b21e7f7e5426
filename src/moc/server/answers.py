"""The JSON answers of the API as pydantic models, so the OpenAPI schema documents each shape.

The catalog builds its records as plain dicts; these models say what is in them, field by
field and in the order the catalog writes them. Times are strings (ISO-8601 UTC with a Z
suffix) as the catalog formats them, not datetimes a model would format again.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

UTC_TIME = "an ISO-8601 UTC time with a Z suffix"


class Health(BaseModel):
    """Whether the server's database and blob folder work, and which back end it uses."""

    status: Literal["ok", "degraded"]
    database: str = Field(description="the metadata back end: sqlite or postgresql")


class FileRecord(BaseModel):
    """One file of a model folder: its path, sha256 and size."""

    path: str
    sha256: str
    size_bytes: int


class MissingFile(FileRecord):
    """A file of an upload the server has not received whole yet."""

    received_bytes: int = Field(description="bytes received so far (chunked uploads resume)")


class VersionFields(BaseModel):
    """What every record of a model version shows, in the catalog's order."""

    seq: int
    model_id: str
    object_id: str = Field(description="the id of the object's first version")
    version: int = Field(description="1 for an object's first version, then 2, 3, ...")
    lab: str
    name: str
    robot: str
    site: str
    scan_kind: str
    tags: list[str]
    description: str
    format_version: str
    created_at: str = Field(description=f"when the robot scanned it: {UTC_TIME}")
    uploaded_at: str = Field(description=f"when it was committed: {UTC_TIME}")
    robot_time_s: float
    human_time_s: float
    crop_count: int
    grasp_attempts: int
    grasp_successes: int
    has_depth: bool
    file_count: int
    size_bytes: int
    thumbnail_path: str | None
    is_latest: bool


class ModelSummary(VersionFields):
    """A model version as lists show it (search results, photo matches)."""

    has_experiences: bool = Field(description="whether it records grasp attempts")


class VersionEntry(BaseModel):
    """One version of an object, in a model record's list of its object's versions."""

    model_id: str
    version: int
    uploaded_at: str
    created_at: str
    scan_kind: str
    grasp_attempts: int
    is_latest: bool


class ModelRecord(VersionFields):
    """A model version with its summary, files and its object's versions (newest first)."""

    summary: dict[str, Any] = Field(description="what the model's web page shows")
    has_experiences: bool = Field(description="whether it records grasp attempts")
    files: list[FileRecord]
    versions: list[VersionEntry]


class SearchPage(BaseModel):
    """One page of search results, newest upload first."""

    items: list[ModelSummary]
    next_cursor: str | None = Field(description="pass as cursor for the next page (None: last)")


class PhotoMatch(ModelSummary):
    """An object ranked for a photo: its latest version and how well it matches."""

    score: float = Field(description="the similarity-weighted share of the nearest crops, 0..1")
    similarity: float = Field(description="the cosine similarity of its nearest crop, 0..1")
    votes: int = Field(description="how many of the nearest crops are of this object")


class PhotoResults(BaseModel):
    """Objects ranked for a photo, best first."""

    results: list[PhotoMatch]
    indexed_objects: int


class Stats(BaseModel):
    """What the server holds: objects, versions, labs, robot and human time, bytes."""

    objects: int
    versions: int
    labs: int
    robot_time_s: float
    human_time_s: float
    size_bytes: int


class Deleted(BaseModel):
    """A model version deleted (hidden; its object's previous version is latest again)."""

    model_id: str
    deleted: bool


class OpenUpload(BaseModel):
    """An open upload and the files the server still needs."""

    upload_id: str
    state: Literal["open"]
    model_id: str
    missing: list[MissingFile]


class StoredUpload(BaseModel):
    """An upload of a model stored already with the same files: nothing to send."""

    upload_id: None
    state: Literal["committed"]
    model_id: str
    missing: list[MissingFile] = Field(description="always empty")
    model: ModelRecord


# Opening an upload answers either; the state says which.
UploadAnswer = Annotated[OpenUpload | StoredUpload, Field(discriminator="state")]


class BlobReceived(BaseModel):
    """A whole file of an upload, received and checked."""

    sha256: str
    size_bytes: int
    complete: bool


class ChunkReceived(BaseModel):
    """A chunk of a file of an upload received: how many bytes the server has of it."""

    sha256: str
    received_bytes: int
    complete: bool


class BundleStored(BaseModel):
    """The files of a bundle, stored in the upload."""

    stored: list[str] = Field(description="the sha256 of every file the bundle held")


class BundleCommitted(ModelRecord):
    """A bundle stored and its upload committed: the new model's record."""

    stored: list[str] = Field(description="the sha256 of every file the bundle held")
