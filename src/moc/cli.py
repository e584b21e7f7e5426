"""The `moc` command: thin subcommands over the packages."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from moc.errors import MocError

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
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _demo_run(args: argparse.Namespace) -> int:
    from moc.sim.snapshot import take_snapshot

    args.out.mkdir(parents=True, exist_ok=True)
    image_path = args.out / "wrist.png"
    summary = take_snapshot(
        object_name=args.object,
        out_path=image_path,
        hand_height_m=0.40,
        yaw_deg=0.0,
        seed=args.seed,
    )
    if args.json:
        _print_summary(summary, as_json=True)
    else:
        print("moc demo: simulated Baxter workcell (MuJoCo), wrist camera over an object")
        _print_summary(summary, as_json=False)
        print(f"wrote the wrist image to {image_path.resolve()}")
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
        words=("model", "validate"),
        help="check an object-model folder (schema, versions, checksums); exit 0 when valid",
        example="moc model validate models/3f2a.../",
        add_arguments=_validate_args,
        run=_validate_run,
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
        else:
            group_name, leaf = command.words
            if group_name not in groups:
                group = top.add_parser(group_name, help=f"{group_name} commands")
                groups[group_name] = group.add_subparsers(
                    dest=f"{group_name}_command", metavar="SUBCOMMAND", required=True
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
