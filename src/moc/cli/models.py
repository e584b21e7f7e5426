"""The model subcommands: validate a model folder; push, pull and search an object database."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from moc.cli.common import Command, client_from_args, print_summary, remote_args
from moc.errors import ConfigError


def _validate_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="object-model folder")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _validate_run(args: argparse.Namespace) -> int:
    from moc.model import format_summary, validate_model

    summary = validate_model(args.path)
    if args.json:
        print(json.dumps(summary.to_dict(), indent=2, sort_keys=True))
    else:
        print(format_summary(summary))
    return 0


def _push_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, nargs="?", help="model folder to upload")
    remote_args(parser, token=True)
    parser.add_argument(
        "--drain", action="store_true", help="also (or only) send the offline queue's models"
    )
    parser.add_argument(
        "--no-queue", action="store_true", help="fail instead of queueing when unreachable"
    )


def push_model(args: argparse.Namespace, folder: Path | None) -> dict[str, object]:
    """Push folder (queueing it when the server is unreachable), then drain the queue."""
    from moc.client import OfflineQueue, ServerUnavailableError

    client = client_from_args(args, need_token=True)
    queue = OfflineQueue()
    out: dict[str, object] = {"server": client.server_url}
    with client:
        if folder is not None:
            try:
                record = client.push(folder)
            except ServerUnavailableError as exc:
                if args.no_queue:
                    raise
                entry = queue.add(folder, client.server_url, error=str(exc))
                out.update(queued=True, queue_file=str(entry.path), error=str(exc))
                return out
            out.update(
                queued=False,
                model_id=record["model_id"],
                object_id=record["object_id"],
                version=record["version"],
                url=f"{client.server_url}/models/{record['model_id']}",
            )
        result = queue.drain(client)
    out.update(drained=result.pushed, drain_failed=result.failed, still_queued=result.remaining)
    return out


def _push_run(args: argparse.Namespace) -> int:
    if args.path is None and not args.drain:
        raise ConfigError("give a model folder to push, or --drain to send the offline queue")
    summary = push_model(args, args.path)
    print_summary(summary, as_json=args.json)
    return 3 if summary.get("queued") else 0


def _pull_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("id", help="model id (a version) or object id (its latest version)")
    parser.add_argument("--out", required=True, type=Path, help="model folder to write")
    parser.add_argument("--force", action="store_true", help="replace an existing folder")
    remote_args(parser, token=False)


def _pull_run(args: argparse.Namespace) -> int:

    client = client_from_args(args, need_token=False)
    with client:
        path = client.pull(args.id, args.out, overwrite=args.force)
    print_summary({"id": args.id, "path": str(path)}, as_json=args.json)
    return 0


def _search_args(parser: argparse.ArgumentParser) -> None:
    from moc.model import SCAN_KINDS

    parser.add_argument("query", nargs="?", default="", help="words of the name or tags")
    parser.add_argument("--photo", type=Path, help="search by this photo (PNG or JPEG) instead")
    parser.add_argument("--lab", help="only this lab's objects")
    parser.add_argument("--robot", help="only objects scanned by this robot")
    parser.add_argument("--kind", choices=SCAN_KINDS, help="only this scan kind")
    parser.add_argument("--limit", type=int, default=20, help="results to show (1-200)")
    remote_args(parser, token=False)


def _search_run(args: argparse.Namespace) -> int:

    client = client_from_args(args, need_token=False)
    with client:
        if args.photo is not None:
            if not args.photo.is_file():
                raise ConfigError(f"--photo {args.photo}: no such file")
            items = client.search_photo(args.photo, top=min(args.limit, 50))["results"]
        else:
            items = client.search(
                args.query, lab=args.lab, robot=args.robot, scan_kind=args.kind, limit=args.limit
            )["items"]
    if args.json:
        print(json.dumps(items, indent=2, sort_keys=True))
        return 0
    if not items:
        print("no objects found")
    for item in items:
        score = f"  score {item['score']:.2f}" if "score" in item else ""
        print(
            f"{item['model_id']}  v{item['version']}  {item['name']}  ({item['lab']}, "
            f"{item['scan_kind']}, {item['crop_count']} crops){score}"
        )
    return 0


COMMANDS: tuple[Command, ...] = (
    Command(
        words=("model", "validate"),
        help="check an object-model folder (schema, versions, checksums); exit 0 when valid",
        example="moc model validate models/3f2a.../",
        add_arguments=_validate_args,
        run=_validate_run,
    ),
    Command(
        words=("push",),
        help="upload a model folder to an object database (queued when it is unreachable)",
        example="moc push models/mug --server http://127.0.0.1:8080 --token moc_...",
        add_arguments=_push_args,
        run=_push_run,
    ),
    Command(
        words=("pull",),
        help="download a model (or an object's latest version) from an object database",
        example="moc pull 6655e87b-... --server http://127.0.0.1:8080 --out models/mug",
        add_arguments=_pull_args,
        run=_pull_run,
    ),
    Command(
        words=("search",),
        help="search an object database by words, filters or a photo",
        example="moc search mug --server http://127.0.0.1:8080",
        add_arguments=_search_args,
        run=_search_run,
    ),
)
