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
stop, reset) or the node refused; 130 interrupted. Errors are one line
``crane-brake-sim: error: ...`` on stderr.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from crane_brake_sim.studies import StudyError

from .common import EXIT_ERROR, EXIT_INTERRUPTED, PROG, CliError, one_line


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse's own convention)
        self.print_usage(sys.stderr)
        print(f"{PROG}: error: {one_line(message)}", file=sys.stderr)
        raise SystemExit(EXIT_ERROR)


def build_parser() -> argparse.ArgumentParser:
    from . import io_map, montecarlo, node_tools, plot, report, simulate, sweep, worstcase

    parser = _Parser(prog=PROG, description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter,
                     epilog="Run 'crane-brake-sim COMMAND --help' for the options of a command.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    simulate.add_parser(sub)
    sweep.add_parser(sub)
    montecarlo.add_parser(sub)
    worstcase.add_parser(sub)
    report.add_parser(sub)
    plot.add_parser(sub)
    node_tools.add_parsers(sub)
    io_map.add_parser(sub)
    return parser


def _version() -> str:
    from crane_brake_sim.recording.run_metadata import package_version

    return package_version()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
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
