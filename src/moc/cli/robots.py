"""The robot subcommands: thin wrappers over the jobs (moc.jobs) on a backend chosen by --robot."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from moc.cli.common import (
    Command,
    client_from_args,
    print_summary,
    progress_printer,
    remote_args,
    robot_arg,
)
from moc.cli.models import push_model
from moc.errors import ConfigError


def _snapshot_args(parser: argparse.ArgumentParser) -> None:
    robot_arg(parser)
    parser.add_argument("--object", required=True, help="object name, e.g. ycb:025_mug or proc:7")
    parser.add_argument("--out", required=True, type=Path, help="PNG file to write")
    parser.add_argument("--height", type=float, default=0.40, help="hand height above table (m)")
    parser.add_argument("--yaw", type=float, default=0.0, help="hand yaw (deg)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _snapshot_run(args: argparse.Namespace) -> int:
    from moc.jobs.snapshot import take_snapshot

    summary = take_snapshot(
        object_name=args.object,
        out_path=args.out,
        hand_height_m=args.height,
        yaw_deg=args.yaw,
        seed=args.seed,
        robot=args.robot,
        robot_options=args.robot_options,
    )
    print_summary(summary, as_json=args.json)
    return 0


def _calibrate_args(parser: argparse.ArgumentParser) -> None:
    robot_arg(parser)
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation episode")
    parser.add_argument(
        "--force", action="store_true", help="measure anew even when the cached calibration serves"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _calibrate_run(args: argparse.Namespace) -> int:
    from moc.jobs.calibrate import calibrate_job

    summary = calibrate_job(
        seed=args.seed,
        force=args.force,
        progress=progress_printer(not args.quiet and not args.json),
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    print_summary(summary, as_json=args.json)
    return 0


def _scan_args(parser: argparse.ArgumentParser) -> None:
    from moc.scan.data import SCAN_KINDS

    robot_arg(parser)
    parser.add_argument("--object", required=True, help="object to scan, e.g. ycb:025_mug")
    parser.add_argument("--kind", choices=SCAN_KINDS, default="basic", help="scan kind")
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
    remote_args(parser, token=True)


def _scan_run(args: argparse.Namespace) -> int:
    from moc.jobs.scan import scan_job

    if args.push:
        client_from_args(
            args, need_token=True
        )  # a missing --server or --token fails before the scan

    summary = scan_job(
        object_name=args.object,
        kind=args.kind,
        out=args.out,
        seed=args.seed,
        overwrite=args.force,
        progress=progress_printer(not args.quiet and not args.json),
        supersedes=args.supersedes,
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    queued = False
    if args.push:
        pushed = push_model(args, args.out)
        queued = bool(pushed.get("queued"))
        summary = {**summary, "push": pushed}
    print_summary(summary, as_json=args.json)
    return 3 if queued else 0


def _detect_args(parser: argparse.ArgumentParser) -> None:
    robot_arg(parser)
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
    from moc.jobs.detect import detect_job

    summary = detect_job(
        models=args.model,
        objects=args.object,
        seed=args.seed,
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    print_summary(summary, as_json=args.json)
    return 0


def _placement_args(parser: argparse.ArgumentParser) -> None:
    """--model, --object, --seed, --json: one model's object put at a seeded random pose."""
    robot_arg(parser)
    parser.add_argument("--model", required=True, type=Path, help="model folder of the object")
    parser.add_argument("--object", help="object to put on the table (default: the model's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the placement")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _localize_run(args: argparse.Namespace) -> int:
    from moc.jobs.localize import localize_job

    summary = localize_job(
        model_path=args.model,
        object_name=args.object,
        seed=args.seed,
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    print_summary(summary, as_json=args.json)
    return 0


def _pick_run(args: argparse.Namespace) -> int:
    from moc.jobs.pick import pick_job

    summary = pick_job(
        model_path=args.model,
        object_name=args.object,
        seed=args.seed,
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    print_summary(summary, as_json=args.json)
    return 0 if summary["success"] else 1


def _learn_args(parser: argparse.ArgumentParser) -> None:
    from moc.learning import BANDITS

    _placement_args(parser)
    parser.add_argument(
        "--algorithm", choices=sorted(BANDITS), default="probably-good", help="grasp bandit"
    )
    parser.add_argument("--budget", type=int, default=20, help="most grasp attempts to make")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _learn_run(args: argparse.Namespace) -> int:
    from moc.jobs.pick import learn_job

    if args.budget < 1:
        raise ConfigError(f"--budget must be >= 1, got {args.budget}")
    summary = learn_job(
        model_path=args.model,
        object_name=args.object,
        algorithm=args.algorithm,
        budget=args.budget,
        seed=args.seed,
        progress=progress_printer(not args.quiet and not args.json),
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    print_summary(summary, as_json=args.json)
    return 0


def _bench_table_args(parser: argparse.ArgumentParser) -> None:
    robot_arg(parser)
    from moc.scan.data import SCAN_KINDS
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
    from moc.jobs.table_setting import table_setting_job

    roles = [r.strip() for r in str(args.objects).split(",") if r.strip()]
    result = table_setting_job(
        seed=args.seed,
        scan_kind=args.scan,
        roles=roles,
        out_dir=args.out,
        progress=progress_printer(not args.quiet and not args.json),
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    path = Path(args.out) / f"table_setting_{args.seed}.json"
    atomic_write_bytes(path, (json.dumps(result, indent=1) + "\n").encode("utf-8"))
    print_summary(result, as_json=args.json)
    return 0


def _demo_args(parser: argparse.ArgumentParser) -> None:
    robot_arg(parser)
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
    from moc.jobs.scan import scan_job
    from moc.jobs.snapshot import take_snapshot
    from moc.model import format_summary, validate_model

    args.out.mkdir(parents=True, exist_ok=True)
    image_path = args.out / "wrist.png"
    snapshot = take_snapshot(
        object_name=args.object,
        out_path=image_path,
        hand_height_m=0.40,
        yaw_deg=0.0,
        seed=args.seed,
        robot=args.robot,
        robot_options=args.robot_options,
    )
    model_dir = args.out / "models" / args.object.replace(":", "_")
    scan = scan_job(
        object_name=args.object,
        kind="basic",
        out=model_dir,
        seed=args.seed,
        overwrite=True,
        progress=progress_printer(not args.json),
        robot=args.robot,
        robot_options=args.robot_options,
    ).to_dict()
    shared = None if args.no_server else _demo_share(args.out, model_dir, args.port)
    if args.json:
        print_summary({"snapshot": snapshot, "scan": scan, "shared": shared}, as_json=True)
        return 0
    print("moc demo: simulated Baxter workcell (MuJoCo)")
    print(f"wrote the wrist image to {image_path.resolve()}")
    print(f"basic scan of {args.object}:")
    print_summary(scan, as_json=False)
    print(format_summary(validate_model(model_dir)))
    if shared is not None:
        how = "started" if shared["server_started"] else "already running"
        print(
            f"object database (embedded SQLite): {shared['server_url']} ({how}, pid "
            f"{shared['server_pid']}; stop it with: kill {shared['server_pid']})"
        )
        print(f"pushed the scanned model; its page: {shared['model_url']}")
    return 0


COMMANDS: tuple[Command, ...] = (
    Command(
        words=("sim", "snapshot"),
        help="spawn an object in the simulated workcell and save a wrist-camera image over it",
        example="moc sim snapshot --object ycb:025_mug --out img.png",
        add_arguments=_snapshot_args,
        run=_snapshot_run,
    ),
    Command(
        words=("calibrate",),
        help="the robot measures its camera, IR sensor and table (the operator helps); cached per robot",
        example="moc calibrate --robot-option realism=lab --robot-option robot_seed=3 --json",
        add_arguments=_calibrate_args,
        run=_calibrate_run,
    ),
    Command(
        words=("scan",),
        help="scan an object on the robot (--robot; the simulated workcell by default), write its model",
        example="moc scan --object ycb:025_mug --kind basic --out models/mug --json",
        add_arguments=_scan_args,
        run=_scan_run,
    ),
    Command(
        words=("detect",),
        help="put objects on the table and find them with the given models",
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
)


DEMO = Command(
    words=("demo",),
    help="run the main job on the embedded default and print a summary",
    example="moc demo --out demo-output",
    add_arguments=_demo_args,
    run=_demo_run,
)
