"""Entry point of the ``geoadapt`` console script.

Every command reports bad input the same way, here: one line ``geoadapt COMMAND: message`` on stderr naming the
key, file or value at fault, and exit status 2; the traceback only with ``--debug`` or ``GEOADAPT_DEBUG=1``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from typing import List, NoReturn, Optional

# Sub-command modules, in the order ``--help`` shows them. Each defines ``add_parser(subparsers)`` and ``run(args)``.
COMMANDS = [
    "geoadapt.cli.list_cmd",
    "geoadapt.cli.data_cmd",
    "geoadapt.cli.train_cmd",
    "geoadapt.cli.eval_cmd",
    "geoadapt.cli.infer_cmd",
    "geoadapt.cli.export_cmd",
    "geoadapt.cli.demo_cmd",
]

DEBUG_VARIABLE = "GEOADAPT_DEBUG"
"""Set to 1 (or pass ``--debug``) to see the full traceback of an error in the input instead of one line."""


class CommandError(SystemExit):
    """A command ended by bad input: exit status 2, after its one-line message was printed to stderr."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


def user_errors() -> tuple:
    """The exceptions that mean bad input or a failed run rather than a bug in geoadapt (RecipeError,
    CheckpointError and RunFolderError are ValueErrors): reported as one line."""
    from geoadapt.train.trainer import NonFiniteLossError

    return ValueError, KeyError, OSError, TypeError, NonFiniteLossError


def _fail(command: str, error: object) -> NoReturn:
    """Print ``geoadapt COMMAND: message`` to stderr and exit with status 2."""
    text = error.args[0] if isinstance(error, KeyError) and error.args else str(error)
    message = text if text.startswith("geoadapt") else f"geoadapt {command}: {text}"
    print(message, file=sys.stderr)
    raise CommandError(message) from None


def _run_command(args: argparse.Namespace, debug: bool) -> int:
    """``args.run(args)`` with logging on; bad input ends it with one line (the traceback only when debugging)."""
    # Under torchrun only rank 0 reports progress; the others speak up for warnings and errors.
    level = logging.INFO if os.environ.get("RANK", "0") == "0" else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.run(args) or 0)
    except SystemExit as error:  # a command's own refusal, SystemExit("geoadapt ...: message")
        if debug or isinstance(error, CommandError) or not isinstance(error.code, str):
            raise
        _fail(args.command, error.code)
    except user_errors() as error:
        if debug:
            raise
        _fail(args.command, error)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="geoadapt",
        description="Adapt ViT 3D-geometry foundation models (DUSt3R, VGGT) with self-supervision from video.")
    parser.add_argument("--debug", action="store_true",
                        help=f"full tracebacks for errors in the input (also {DEBUG_VARIABLE}=1); taken anywhere "
                             "on the line")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMANDS:
        module = importlib.import_module(module_name)
        command = module.add_parser(subparsers)
        command.set_defaults(run=module.run)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")
    args, extra = parser.parse_known_args([item for item in argv if item != "--debug"])
    # Commands with trailing key=value overrides take them anywhere on the line (after options too).
    if extra and hasattr(args, "overrides") and all("=" in item and not item.startswith("-") for item in extra):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    return _run_command(args, debug)


if __name__ == "__main__":
    sys.exit(main())
