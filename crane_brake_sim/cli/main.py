"""``crane-brake-sim``: offline studies with the braking model (no ROS graph needed).

Commands::

    crane-brake-sim simulate [SCENARIO.yaml] [--set KEY=VALUE ...] [--duration S]
                             [--out RUN.mcap] [--csv DIR] [--json FILE] [--plot DIR]
    crane-brake-sim simulate --from FILE.mcap [--tolerance-torque N_M ...]
    crane-brake-sim sweep [SCENARIO.yaml] --grid KEY=VALUES ... [--grid-file GRID.yaml]
                          [--out TABLE.csv|TABLE.parquet] [--jobs N] [--scheduler ADDR]
                          [--plot DIR]
    crane-brake-sim montecarlo STUDY.yaml [--runs N] [--out RUNS.parquet] [--scheduler ADDR]
                          [--report DIR]
    crane-brake-sim worstcase [SCENARIO.yaml] --bound KEY=LO:HI ... [--maximize COLUMN]
    crane-brake-sim report FILE.mcap [--plot DIR] [--json FILE]
    crane-brake-sim plot TABLE.csv --out DIR [--x KEY] [--panels KEY] [--y COLUMN]
    crane-brake-sim watch | stop | reset [--namespace /crane] [--timeout S]   (a running node)
    crane-brake-sim io-map [--format md|csv|json] [--config SCENARIO.yaml]   (fieldbus map)

Exit status: 0 success; 1 ``simulate --from``: the re-run differs from the recording beyond
the tolerance; 2 bad input (unknown parameter, value out of range, unreadable or foreign MCAP,
...); 3 the model failed (or some sweep runs failed); 4 no running node found (watch,
stop, reset); 5 the node refused; 6 more than one node answers (without --all);
130 interrupted. Errors are one line
``crane-brake-sim: error: ...`` on stderr.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import NamedTuple, Sequence

from crane_brake_sim.process import prepare_process
from crane_brake_sim.studies import StudyError

from .common import EXIT_ERROR, EXIT_INTERRUPTED, PROG, CliError, one_line


class Command(NamedTuple):
    """A subcommand: the module that defines it (its ``add_parser(sub)`` registers it, or
    ``add_parsers(sub)`` registers this and its siblings) and the line ``--help`` lists."""

    module: str
    help: str


# The verbs as data, as ros2cli registers its verbs: ``crane-brake-sim --help`` lists them
# from here and imports none of them; a command line imports only the module of its verb
# (test_cli_startup.py checks that these lines are the ones the modules register).
COMMANDS: dict[str, Command] = {
    "simulate": Command("simulate", "run one scenario (or re-run a recording with --from)"),
    "sweep": Command("sweep", "run a parameter grid in parallel (locally or on Dask) into a "
                              "resumable CSV or Parquet table (+ plots)"),
    "montecarlo": Command("montecarlo", "Monte Carlo study: uncertain parameters, runs table, "
                                        "report"),
    "worstcase": Command("worstcase", "search an operating envelope for the worst case of a "
                                      "quantity"),
    "report": Command("report", "summary table and standard plots of a recorded run (MCAP)"),
    "plot": Command("plot", "plots of an existing sweep table"),
    "watch": Command("node_tools", "live table of a running node's telemetry and status"),
    "stop": Command("node_tools", "send the emergency stop to a running node"),
    "reset": Command("node_tools", "reset a running node (new run from steady motion)"),
    "io-map": Command("io_map", "the fieldbus (Modbus/TCP, OPC UA) I/O map"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse's own convention)
        self.print_usage(sys.stderr)
        print(f"{PROG}: error: {one_line(message)}", file=sys.stderr)
        raise SystemExit(EXIT_ERROR)


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show program's version number and exit"):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {_version()}")
        parser.exit()


def chosen_command(argv: Sequence[str]) -> str | None:
    """The verb of a command line: its first word that is not an option (the tool's own
    options, --help and --version, take no value), if it names a command."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def add_command(sub, name: str) -> None:
    """Import the module of command ``name`` and let it register its parser(s)."""
    module = importlib.import_module(f"{__package__}.{COMMANDS[name].module}")
    register = getattr(module, "add_parser", None) or module.add_parsers
    register(sub)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of ``argv``: the chosen command's parser in full (its module imported),
    every other command as a name and a help line (ros2cli's ``add_subparsers_on_demand``).
    ``argv=None``: every command in full."""
    parser = _Parser(prog=PROG, description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter,
                     epilog="Run 'crane-brake-sim COMMAND --help' for the options of a command.")
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = list(COMMANDS) if argv is None else [chosen_command(argv)]
    modules = {COMMANDS[name].module for name in chosen if name}
    for name, command in COMMANDS.items():
        if name in sub.choices:  # registered with a sibling (add_parsers), in table order
            continue
        if command.module in modules:
            add_command(sub, name)
        else:  # a placeholder: never parsed (chosen_command would have picked it)
            sub.add_parser(name, help=command.help, add_help=False)
    return parser


def _version() -> str:
    from crane_brake_sim.recording.run_metadata import package_version

    return package_version()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    prepare_process()  # BLAS threads and heap, before a command imports numpy
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return exc.code
    except BrokenPipeError:  # e.g. piped into head: stop quietly
        try:
            import os

            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except StudyError as exc:  # studies/: bad input, or a study that cannot go on
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return exc.code or EXIT_ERROR
    except ValueError as exc:  # ConfigError and friends that were not wrapped
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # e.g. disk full while writing an output
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"{PROG}: error: {where}{one_line(exc.strerror or exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def console_main() -> None:
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    console_main()
