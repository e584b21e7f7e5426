"""The `moc` command: thin subcommands over the packages."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from moc.errors import ConfigError, MocError

if TYPE_CHECKING:
    from moc.client import Client
    from moc.server.app import ServerSettings

Handler = Callable[[argparse.Namespace], int]


@dataclass(frozen=True, kw_only=True)
class Command:
    """One subcommand: its words, help, an example, how to add arguments and what it runs."""

    words: tuple[str, ...]
    help: str
    example: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Handler


def _snapshot_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", required=True, help="object name, e.g. ycb:025_mug or proc:7")
    parser.add_argument("--out", required=True, type=Path, help="PNG file to write")
    parser.add_argument("--height", type=float, default=0.40, help="hand height above table (m)")
    parser.add_argument("--yaw", type=float, default=0.0, help="hand yaw (deg)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _snapshot_run(args: argparse.Namespace) -> int:
    from moc.sim.snapshot import take_snapshot

    summary = take_snapshot(
        object_name=args.object,
        out_path=args.out,
        hand_height_m=args.height,
        yaw_deg=args.yaw,
        seed=args.seed,
    )
    _print_summary(summary, as_json=args.json)
    return 0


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


def _demo_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder")
    parser.add_argument("--object", default="ycb:025_mug", help="object to show")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    parser.add_argument("--port", type=int, default=8080, help="port of the demo's server")
    parser.add_argument(
        "--no-server", action="store_true", help="do not start a server or push the model"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _demo_share(out: Path, model_dir: Path, port: int) -> dict[str, object]:
    """Start (or reuse) the demo's embedded server, push the model; where to see it."""
    from moc.client import Client
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine
    from moc.server.local import ensure_local_server

    data = out / "server"
    server = ensure_local_server(data, port=port)
    token_file = data / "demo-token"
    if token_file.is_file():
        token = token_file.read_text().strip()
    else:
        catalog = Catalog(make_engine(f"sqlite:///{data / 'moc.sqlite3'}"))
        token = catalog.create_token("demo-lab", label="moc demo")
        token_file.write_text(token + "\n")
        token_file.chmod(0o600)
    with Client(server.url, token=token) as client:
        record = client.push(model_dir)
    return {
        "server_url": server.url + "/",
        "server_pid": server.pid,
        "server_started": server.started,
        "server_log": str(server.log),
        "model_url": f"{server.url}/models/{record['model_id']}",
        "model_id": record["model_id"],
    }


def _demo_run(args: argparse.Namespace) -> int:
    from moc.model import format_summary, validate_model
    from moc.sim.snapshot import take_snapshot
    from moc.sim.workflows import scan_in_sim

    args.out.mkdir(parents=True, exist_ok=True)
    image_path = args.out / "wrist.png"
    snapshot = take_snapshot(
        object_name=args.object,
        out_path=image_path,
        hand_height_m=0.40,
        yaw_deg=0.0,
        seed=args.seed,
    )
    model_dir = args.out / "models" / args.object.replace(":", "_")
    scan = scan_in_sim(
        object_name=args.object,
        kind="basic",
        out=model_dir,
        seed=args.seed,
        overwrite=True,
        progress=_progress_printer(not args.json),
    )
    shared = None if args.no_server else _demo_share(args.out, model_dir, args.port)
    if args.json:
        _print_summary({"snapshot": snapshot, "scan": scan, "shared": shared}, as_json=True)
        return 0
    print("moc demo: simulated Baxter workcell (MuJoCo)")
    print(f"wrote the wrist image to {image_path.resolve()}")
    print(f"basic scan of {args.object}:")
    _print_summary(scan, as_json=False)
    print(format_summary(validate_model(model_dir)))
    if shared is not None:
        how = "started" if shared["server_started"] else "already running"
        print(
            f"object database (embedded SQLite): {shared['server_url']} ({how}, pid "
            f"{shared['server_pid']}; stop it with: kill {shared['server_pid']})"
        )
        print(f"pushed the scanned model; its page: {shared['model_url']}")
    return 0


def _progress_printer(enabled: bool) -> Callable[[str, int, int], None] | None:
    """A progress callback drawing one bar per phase on stderr (moc.progress)."""
    from moc.progress import terminal_progress

    return terminal_progress(enabled)


def _scan_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", required=True, help="object to scan, e.g. ycb:025_mug")
    parser.add_argument("--kind", choices=("basic", "minimal"), default="basic", help="scan kind")
    parser.add_argument("--out", required=True, type=Path, help="model folder to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation and scan")
    parser.add_argument("--force", action="store_true", help="replace an existing model folder")
    parser.add_argument(
        "--supersedes",
        metavar="MODEL_ID",
        help="this is a re-scan: the new model is the next version of that model's object",
    )
    parser.add_argument(
        "--push", action="store_true", help="upload the model to --server after the scan"
    )
    parser.add_argument(
        "--no-queue", action="store_true", help="with --push: fail instead of queueing"
    )
    _remote_args(parser, token=True)


def _scan_run(args: argparse.Namespace) -> int:
    from moc.sim.workflows import scan_in_sim

    if args.push:
        _client(args, need_token=True)  # a missing --server or --token fails before the scan

    summary = scan_in_sim(
        object_name=args.object,
        kind=args.kind,
        out=args.out,
        seed=args.seed,
        overwrite=args.force,
        progress=_progress_printer(not args.quiet and not args.json),
        supersedes=args.supersedes,
    )
    queued = False
    if args.push:
        pushed = push_model(args, args.out)
        queued = bool(pushed.get("queued"))
        summary = {**summary, "push": pushed}
    _print_summary(summary, as_json=args.json)
    return 3 if queued else 0


def _detect_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", required=True, action="append", type=Path, help="model folder (repeatable)"
    )
    parser.add_argument(
        "--object",
        action="append",
        help="object to put on the table (repeatable; default: the models' objects)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _detect_run(args: argparse.Namespace) -> int:
    from moc.sim.workflows import detect_in_sim

    summary = detect_in_sim(models=args.model, objects=args.object, seed=args.seed)
    _print_summary(summary, as_json=args.json)
    return 0


def _placement_args(parser: argparse.ArgumentParser) -> None:
    """--model, --object, --seed, --json: one model's object put at a seeded random pose."""
    parser.add_argument("--model", required=True, type=Path, help="model folder of the object")
    parser.add_argument("--object", help="object to put on the table (default: the model's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the placement")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _localize_run(args: argparse.Namespace) -> int:
    from moc.sim.workflows import localize_in_sim

    summary = localize_in_sim(model_path=args.model, object_name=args.object, seed=args.seed)
    _print_summary(summary, as_json=args.json)
    return 0


def _pick_run(args: argparse.Namespace) -> int:
    from moc.sim.workflows import pick_in_sim

    summary = pick_in_sim(model_path=args.model, object_name=args.object, seed=args.seed)
    _print_summary(summary, as_json=args.json)
    return 0 if summary["success"] else 1


def _bench_table_args(parser: argparse.ArgumentParser) -> None:
    from moc.scan.basic import SCAN_KINDS
    from moc.tasks.table_setting import PLACE_SETTING

    parser.add_argument("--seed", type=int, default=0, help="seed of the scans and the layout")
    parser.add_argument(
        "--scan", choices=SCAN_KINDS, default="basic", help="scan kind for every object"
    )
    parser.add_argument(
        "--objects",
        default=",".join(g.role for g in PLACE_SETTING),
        help="comma-separated roles of the setting to run (a shorter run with fewer)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("table-setting"),
        help="folder for the result JSON and the picture of the final table",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _bench_table_run(args: argparse.Namespace) -> int:
    from moc.fileio import atomic_write_bytes
    from moc.sim.table_setting import run_table_setting

    roles = [r.strip() for r in str(args.objects).split(",") if r.strip()]
    result = run_table_setting(
        seed=args.seed,
        scan_kind=args.scan,
        roles=roles,
        out_dir=args.out,
        progress=_progress_printer(not args.quiet and not args.json),
    )
    path = Path(args.out) / f"table_setting_{args.seed}.json"
    atomic_write_bytes(path, (json.dumps(result, indent=1) + "\n").encode("utf-8"))
    _print_summary(result, as_json=args.json)
    return 0


def _learn_args(parser: argparse.ArgumentParser) -> None:
    from moc.learning import BANDITS

    _placement_args(parser)
    parser.add_argument(
        "--algorithm", choices=sorted(BANDITS), default="probably-good", help="grasp bandit"
    )
    parser.add_argument("--budget", type=int, default=20, help="most grasp attempts to make")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _learn_run(args: argparse.Namespace) -> int:
    from moc.sim.workflows import learn_in_sim

    if args.budget < 1:
        raise ConfigError(f"--budget must be >= 1, got {args.budget}")
    summary = learn_in_sim(
        model_path=args.model,
        object_name=args.object,
        algorithm=args.algorithm,
        budget=args.budget,
        seed=args.seed,
        progress=_progress_printer(not args.quiet and not args.json),
    )
    _print_summary(summary, as_json=args.json)
    return 0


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


def _remote_args(parser: argparse.ArgumentParser, *, token: bool) -> None:
    """--server (and --token): which object database, as whom (env MOC_SERVER, MOC_TOKEN)."""
    parser.add_argument(
        "--server", default=os.environ.get("MOC_SERVER"), help="server URL (env MOC_SERVER)"
    )
    parser.add_argument(
        "--token",
        default=os.environ.get("MOC_TOKEN"),
        help="lab API token (env MOC_TOKEN)" + ("" if token else "; only for private servers"),
    )
    parser.add_argument(
        "--retries", type=int, default=6, help="tries per request before giving up (default 6)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _client(args: argparse.Namespace, *, need_token: bool) -> Client:
    from moc.client import Client, RetryPolicy

    if not args.server:
        raise ConfigError("no server: pass --server URL or set MOC_SERVER")
    if need_token and not args.token:
        raise ConfigError("no token: pass --token T or set MOC_TOKEN (moc token create --lab NAME)")
    if args.retries < 1:
        raise ConfigError(f"--retries must be >= 1, got {args.retries}")
    return Client(
        args.server,
        token=args.token,
        retry=RetryPolicy(attempts=args.retries),
        progress=_byte_progress(not args.quiet and not args.json),
    )


def _byte_progress(enabled: bool) -> Callable[[str, int, int], None] | None:
    """A progress callback for transfers (bytes shown in KiB, MiB, ... with a rate)."""
    from moc.progress import terminal_progress

    return terminal_progress(enabled, byte_units=True)


def _push_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, nargs="?", help="model folder to upload")
    _remote_args(parser, token=True)
    parser.add_argument(
        "--drain", action="store_true", help="also (or only) send the offline queue's models"
    )
    parser.add_argument(
        "--no-queue", action="store_true", help="fail instead of queueing when unreachable"
    )


def push_model(args: argparse.Namespace, folder: Path | None) -> dict[str, object]:
    """Push folder (queueing it when the server is unreachable), then drain the queue."""
    from moc.client import OfflineQueue, ServerUnavailableError

    client = _client(args, need_token=True)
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
    _print_summary(summary, as_json=args.json)
    return 3 if summary.get("queued") else 0


def _pull_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("id", help="model id (a version) or object id (its latest version)")
    parser.add_argument("--out", required=True, type=Path, help="model folder to write")
    parser.add_argument("--force", action="store_true", help="replace an existing folder")
    _remote_args(parser, token=False)


def _pull_run(args: argparse.Namespace) -> int:

    client = _client(args, need_token=False)
    with client:
        path = client.pull(args.id, args.out, overwrite=args.force)
    _print_summary({"id": args.id, "path": str(path)}, as_json=args.json)
    return 0


def _search_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("query", nargs="?", default="", help="words of the name or tags")
    parser.add_argument("--photo", type=Path, help="search by this photo (PNG or JPEG) instead")
    parser.add_argument("--lab", help="only this lab's objects")
    parser.add_argument("--robot", help="only objects scanned by this robot")
    parser.add_argument("--kind", choices=("basic", "minimal"), help="only this scan kind")
    parser.add_argument("--limit", type=int, default=20, help="results to show (1-200)")
    _remote_args(parser, token=False)


def _search_run(args: argparse.Namespace) -> int:

    client = _client(args, need_token=False)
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


def _print_summary(summary: dict[str, object], *, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2, sort_keys=True))
        return
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {text}")


COMMANDS: tuple[Command, ...] = (
    Command(
        words=("sim", "snapshot"),
        help="spawn an object in the simulated workcell and save a wrist-camera image over it",
        example="moc sim snapshot --object ycb:025_mug --out img.png",
        add_arguments=_snapshot_args,
        run=_snapshot_run,
    ),
    Command(
        words=("scan",),
        help="scan an object in the simulated workcell and write its model folder",
        example="moc scan --object ycb:025_mug --kind basic --out models/mug --json",
        add_arguments=_scan_args,
        run=_scan_run,
    ),
    Command(
        words=("detect",),
        help="put objects on the simulated table and find them with the given models",
        example="moc detect --model models/mug --model models/bowl",
        add_arguments=_detect_args,
        run=_detect_run,
    ),
    Command(
        words=("localize",),
        help="put an object at a random pose and localize it by visual servoing",
        example="moc localize --model models/mug --seed 3",
        add_arguments=_placement_args,
        run=_localize_run,
    ),
    Command(
        words=("pick",),
        help="put an object at a random pose, find it and pick it with the model's best grasp",
        example="moc pick --object ycb:025_mug --model models/mug --json",
        add_arguments=_placement_args,
        run=_pick_run,
    ),
    Command(
        words=("learn",),
        help="learn which grasp works by trying them (a bandit); attempts go into the model",
        example="moc learn --object ycb:025_mug --model models/mug --algorithm pcb --budget 20",
        add_arguments=_learn_args,
        run=_learn_run,
    ),
    Command(
        words=("bench", "table-setting"),
        help="scan the six YCB table-setting objects, scatter them, set the table, score it",
        example="moc bench table-setting --seed 1 --out table-setting",
        add_arguments=_bench_table_args,
        run=_bench_table_run,
    ),
    Command(
        words=("model", "validate"),
        help="check an object-model folder (schema, versions, checksums); exit 0 when valid",
        example="moc model validate models/3f2a.../",
        add_arguments=_validate_args,
        run=_validate_run,
    ),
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
    Command(
        words=("demo",),
        help="run the main job on the embedded default and print a summary",
        example="moc demo --out demo-output",
        add_arguments=_demo_args,
        run=_demo_run,
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand in COMMANDS."""
    parser = argparse.ArgumentParser(
        prog="moc",
        description="moc: scan objects, build object models, pick them up, share them.",
        epilog="examples:\n" + "\n".join(f"  {c.example}" for c in COMMANDS),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    top = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    commands_by_word: dict[str, argparse.ArgumentParser] = {}
    for command in COMMANDS:
        epilog = f"example:\n  {command.example}"
        if len(command.words) == 1:
            sub = top.add_parser(
                command.words[0],
                help=command.help,
                description=command.help,
                epilog=epilog,
                formatter_class=argparse.RawDescriptionHelpFormatter,
            )
            commands_by_word[command.words[0]] = sub
        else:
            group_name, leaf = command.words
            if group_name not in groups:
                # A word that is a command of its own (serve) takes optional subcommands
                # (serve gc); any other group needs one.
                own = commands_by_word.get(group_name)
                group = own or top.add_parser(group_name, help=f"{group_name} commands")
                groups[group_name] = group.add_subparsers(
                    dest=f"{group_name}_command", metavar="SUBCOMMAND", required=own is None
                )
            sub = groups[group_name].add_parser(
                leaf,
                help=command.help,
                description=command.help,
                epilog=epilog,
                formatter_class=argparse.RawDescriptionHelpFormatter,
            )
        command.add_arguments(sub)
        sub.set_defaults(handler=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `moc` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.handler(args)
    except MocError as error:
        print(f"moc: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("moc: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
