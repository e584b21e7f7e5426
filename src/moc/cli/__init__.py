"""The `moc` command: thin subcommands over the jobs, the client and the server."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from moc.cli import models, robots, servers
from moc.cli.common import Command
from moc.errors import MocError

# Every subcommand, in the order `moc --help` lists them; a group's own command (serve)
# comes before its subcommands (serve gc).
COMMANDS: tuple[Command, ...] = (
    *robots.COMMANDS,
    *models.COMMANDS[:1],
    *servers.COMMANDS,
    *models.COMMANDS[1:],
    robots.DEMO,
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
