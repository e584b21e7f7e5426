"""The server subcommands: run the object database, collect its garbage, manage lab tokens."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from moc.cli.common import Command
from moc.errors import ConfigError

if TYPE_CHECKING:
    from moc.server.app import ServerSettings


def _server_args(parser: argparse.ArgumentParser) -> None:
    """--data and --database: where a server keeps its models and metadata."""
    parser.add_argument("--data", type=Path, default=Path("moc-data"), help="data folder")
    parser.add_argument(
        "--database",
        help="metadata database URL (default: SQLite in the data folder), e.g. "
        "postgresql://user@host:5432/moc",
    )


def _server_settings(args: argparse.Namespace) -> ServerSettings:
    from moc.server.policy import ServerLimits
    from moc.server.settings import ServerSettings

    return ServerSettings(
        data_dir=args.data,
        database_url=args.database,
        public_reads=not getattr(args, "private", False),
        limits=ServerLimits().with_settings(list(getattr(args, "limit", None) or [])),
    )


def _limit_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--limit",
        action="append",
        metavar="NAME=VALUE",
        help="set one of the server's limits (repeatable), e.g. --limit max_request_bytes=1048576 "
        "or --limit model.max_image_pixels=1048576; docs/server.md lists them",
    )


def _serve_args(parser: argparse.ArgumentParser) -> None:
    _server_args(parser)
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=8080, help="port to listen on")
    parser.add_argument("--private", action="store_true", help="reads need a token too")
    parser.add_argument(
        "--workers", type=int, default=1, help="server processes (one per core for a busy server)"
    )
    _limit_arg(parser)


def _serve_run(args: argparse.Namespace) -> int:
    from moc.server.app import SETTINGS_ENV, create_app
    from moc.server.serve import run

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be 0..65535, got {args.port}")
    if not 1 <= args.workers <= 64:
        raise ConfigError(f"--workers must be 1..64, got {args.workers}")
    settings = _server_settings(args)
    app = create_app(settings)  # also checks the database and migrates it, once
    print(
        f"moc serve: {settings.resolved_database_url.split(':', 1)[0]} metadata, "
        f"data in {Path(settings.data_dir).resolve()}, {args.workers} worker(s), "
        f"http://{args.host}:{args.port}/",
        file=sys.stderr,
        flush=True,
    )
    run(
        settings,
        host=args.host,
        port=args.port,
        workers=args.workers,
        app=app,
        settings_env=SETTINGS_ENV,
    )
    return 0


def _gc_args(parser: argparse.ArgumentParser) -> None:
    _server_args(parser)
    parser.add_argument(
        "--grace-s",
        type=float,
        default=None,
        help="collect only blobs untouched this long (default: the gc_grace_s limit, 1 h); "
        "0 is safe only while no upload runs",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    _limit_arg(parser)


def _gc_run(args: argparse.Namespace) -> int:
    from moc.server.blobs import BlobStore
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine
    from moc.server.gc import collect, describe

    settings = _server_settings(args)
    limits = settings.limits
    grace = limits.gc_grace_s if args.grace_s is None else args.grace_s
    if grace < 0:
        raise ConfigError(f"--grace-s must be >= 0, got {grace}")
    if not Path(settings.data_dir).is_dir():
        raise ConfigError(f"no server data folder at {settings.data_dir} (--data)")
    catalog = Catalog(make_engine(settings.resolved_database_url))
    catalog.migrate()
    store = BlobStore(Path(settings.data_dir) / "blobs", max_blob_bytes=limits.max_blob_bytes)
    report = collect(catalog, store, grace_s=grace, stale_upload_s=limits.stale_upload_s)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print(f"moc serve gc: {describe(report)}")
    return 0


def _token_args(parser: argparse.ArgumentParser) -> None:
    _server_args(parser)
    parser.add_argument("--lab", required=True, help="lab the token writes for (created if new)")
    parser.add_argument("--label", default="", help="a note saying who or what uses the token")


def _token_run(args: argparse.Namespace) -> int:
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    settings = _server_settings(args)
    Path(settings.data_dir).mkdir(parents=True, exist_ok=True)
    catalog = Catalog(make_engine(settings.resolved_database_url))
    catalog.migrate()
    token = catalog.create_token(args.lab, label=args.label)
    print(token)
    print(
        f"moc token create: a write token for lab {args.lab}; it is shown only now", file=sys.stderr
    )
    return 0


def _revoke_args(parser: argparse.ArgumentParser) -> None:
    _server_args(parser)
    parser.add_argument("--lab", required=True, help="lab whose tokens stop working")


def _revoke_run(args: argparse.Namespace) -> int:
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    settings = _server_settings(args)
    catalog = Catalog(make_engine(settings.resolved_database_url))
    catalog.migrate()
    revoked = catalog.revoke_tokens(args.lab)
    print(
        f"moc token revoke: {revoked} token(s) of lab {args.lab} revoked; running servers "
        "refuse them within 5 s",
        file=sys.stderr,
    )
    return 0


COMMANDS: tuple[Command, ...] = (
    Command(
        words=("serve",),
        help="run the object database server (website at /, API docs at /docs)",
        example="moc serve --data moc-data --port 8080",
        add_arguments=_serve_args,
        run=_serve_run,
    ),
    Command(
        words=("serve", "gc"),
        help="collect garbage once: stale uploads and blobs no model references",
        example="moc serve gc --data moc-data",
        add_arguments=_gc_args,
        run=_gc_run,
    ),
    Command(
        words=("token", "create"),
        help="create a lab's API token on the server's database (printed once)",
        example="moc token create --lab brown-h2r --data moc-data",
        add_arguments=_token_args,
        run=_token_run,
    ),
    Command(
        words=("token", "revoke"),
        help="revoke every API token of a lab (its writes are refused from then on)",
        example="moc token revoke --lab brown-h2r --data moc-data",
        add_arguments=_revoke_args,
        run=_revoke_run,
    ),
)
