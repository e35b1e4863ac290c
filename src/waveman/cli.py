"""The one ``waveman`` command (also ``python -m waveman``); each pipeline stage registers its subcommands.

Every stage module in :data:`STAGES` defines ``register(subparsers)``. Bad input of any kind ends
in one line on stderr, ``waveman CMD: error: ...``, and exit status 2; an interrupt exits 130.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from types import ModuleType

from . import __version__
from .configio import ConfigError
from .dashboard import cli as dashboard_cli
from .evaluate import cli as evaluate_cli
from .features import cli as features_cli
from .io import import_cli, inspect_cli
from .io.ti import TIError
from .radar import demo as radar_demo
from .robot import cli as robot_cli
from .robot.backends.unitree import BackendUnavailable
from .runtime import cli as runtime_cli
from .scene import calibration_cli
from .scene import cli as scene_cli
from .train import cli as train_cli
from .train import enroll_cli

#: Stage modules, in pipeline order; each adds its subcommands.
STAGES: tuple[ModuleType, ...] = (
    radar_demo,       # radar-demo, radar-info
    scene_cli,        # simulate, show
    calibration_cli,  # calibrate
    import_cli,       # import mhomeges
    features_cli,     # features
    train_cli,        # train, export
    enroll_cli,       # enroll
    evaluate_cli,     # evaluate
    runtime_cli,      # serve, demo
    robot_cli,        # robot
    dashboard_cli,    # dashboard, collect
    inspect_cli,      # inspect
)

#: What bad input raises: reported as one line and exit status 2, never a traceback.
#: ValueError covers ConfigError, DatasetError, BundleError, MHomeGesError and TOML/JSON decoding;
#: OSError covers missing, unreadable and wrong-kind paths (and a lost serial port).
EXPECTED_ERRORS = (ConfigError, ValueError, OSError, TIError, BackendUnavailable)

LOG_LEVELS = ("debug", "info", "warning", "error")

log = logging.getLogger(__name__)


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line (``waveman CMD: error: ...``), status 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``waveman`` parser with every stage's subcommands."""
    parser = _Parser(prog="waveman",
                     description="WaveMan: room-scale mmWave gesture interaction with humanoid robots.")
    parser.add_argument("--version", action="version", version=f"waveman {__version__}")
    parser.add_argument("--log-level", choices=LOG_LEVELS, default="info",
                        help="messages on stderr at this level and above (default info)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in STAGES:
        module.register(sub)
    _name_commands(parser)
    return parser


def _name_commands(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand's namespace its full name (``evaluate cross-position``) for error lines."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.set_defaults(command_name=sub.prog.removeprefix("waveman "))
                _name_commands(sub)


def setup_logging(level: str, quiet: bool = False) -> None:
    """Human-readable messages of ``waveman.*`` on stderr, at ``level`` (at least warning when ``quiet``)."""
    logging.basicConfig(format="%(message)s", stream=sys.stderr)
    number = getattr(logging, level.upper())
    logging.getLogger("waveman").setLevel(max(number, logging.WARNING) if quiet else number)


def one_line(exc: BaseException) -> str:
    """The exception as one line: ``PATH: reason`` for OS errors, newlines folded into ``; ``."""
    if isinstance(exc, OSError) and exc.strerror:
        where = ": ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        text = f"{where}: {exc.strerror}" if where else exc.strerror
    else:
        text = str(exc)
    parts = [line.strip() for line in text.splitlines() if line.strip()]
    return "; ".join(parts) or type(exc).__name__


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (tests capture stdout)
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one ``waveman`` command; the exit status (0 ok, 2 bad input, 130 interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version or a usage error (already printed as one line)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    logger = logging.getLogger("waveman")
    level = logger.level
    setup_logging(args.log_level, quiet=getattr(args, "quiet", False))
    name = getattr(args, "command_name", args.command)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader of stdout went away (``| head``): not an error to report
        _silence_stdout()
        return 1
    except EXPECTED_ERRORS as exc:
        print(f"waveman {name}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"waveman {name}: interrupted", file=sys.stderr)
        return 130
    finally:
        logger.setLevel(level)  # a run's level does not outlive it (main is also called in-process)


if __name__ == "__main__":
    sys.exit(main())
