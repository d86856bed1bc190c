"""The `catgait` command line: one module per group of subcommands, each with `register(subparsers)`.

Every subcommand reports bad input as one line on stderr and exit code 2 (`CLIError`), never a
traceback. Heavy libraries are imported by the command that uses them, so `catgait evaluate` does not
pay for FastAPI or Ray.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


class CLIError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too; keep it short)
        sys.stderr.write(f"catgait: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Every subcommand. The command modules import only the standard library and numpy at the top;
    what a command needs (FastAPI, Ray, PyBullet, PyTorch) is imported when it runs."""
    from service.cli import (
        client_commands,
        climb_commands,
        core_commands,
        cpg_commands,
        db_commands,
        gaits_commands,
        replay_commands,
        report_commands,
        run_commands,
        serve_commands,
    )

    parser = _Parser(prog="catgait", description="Distributed evolutionary gait optimisation")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module in (core_commands, db_commands, run_commands, client_commands, serve_commands, cpg_commands,
                   replay_commands, gaits_commands, report_commands, climb_commands):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except CLIError as exc:
        sys.stderr.write(f"catgait: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("catgait: interrupted\n")
        return 130
    except BrokenPipeError:  # `catgait status --json | head`: the reader left; stop quietly, as `cat` would
        _silence_stdout()
        return 141


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not raise again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
