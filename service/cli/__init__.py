"""The `catgait` command line: one module per group of subcommands, each with `register(subparsers)`.

Every subcommand reports bad input as one line on stderr and exit code 2 (`CLIError`), never a
traceback. Modules are imported lazily so `catgait evaluate` does not pay for FastAPI or Ray.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# module name -> subcommands it registers (so `catgait --help` lists them without importing all)
COMMAND_MODULES: dict[str, tuple[str, ...]] = {
    "service.cli.core_commands": ("evaluate", "urdf", "demo"),
    "service.cli.db_commands": ("db",),
    "service.cli.run_commands": ("run-job",),
    "service.cli.client_commands": ("submit", "status", "pause", "resume", "cancel", "export", "problems"),
    "service.cli.serve_commands": ("serve", "worker"),
    "service.cli.cpg_commands": ("init-cpg",),
    "service.cli.replay_commands": ("replay",),
    "service.cli.gaits_commands": ("gaits",),
    "service.cli.report_commands": ("report",),
}


class CLIError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too; keep it short)
        sys.stderr.write(f"catgait: error: {message}\n")
        raise SystemExit(2)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="catgait", description="Distributed evolutionary gait optimisation")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    wanted = argv[0] if argv else None
    for module_name, commands in COMMAND_MODULES.items():
        if wanted is not None and wanted not in commands and not wanted.startswith("-"):
            for c in commands:  # placeholder so `catgait --help`/unknown command messages list it
                sub.add_parser(c, add_help=False)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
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
