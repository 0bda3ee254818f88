"""``crane-brake-sim io-map``: the fieldbus I/O map for a PLC engineer's import."""
from __future__ import annotations

import sys

from .common import EXIT_OK, CliError


def run(args) -> int:
    from crane_brake_sim.fieldbus.io_format import docs_page, render
    from crane_brake_sim.fieldbus.io_map import io_map

    names = ("brake4", "brake6")
    if args.config:
        from crane_brake_sim.model.parameters import ConfigError, load_config

        try:
            names = tuple(b.name for b in load_config(args.config).brakes)
        except (ConfigError, OSError) as exc:
            raise CliError(f"{args.config}: {exc}") from None
    try:
        signals = io_map(names)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    text = docs_page(signals) if args.page else render(signals, args.format)
    sys.stdout.write(text)
    return EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("io-map", help="the fieldbus (Modbus/TCP, OPC UA) I/O map",
                       description="Print the I/O map of the node's Modbus/TCP and OPC UA "
                                   "gateways: every signal with direction, type, unit, "
                                   "scaling, range, Modbus table and address, OPC UA path.")
    p.add_argument("--format", choices=("md", "csv", "json"), default="md")
    p.add_argument("--config", metavar="SCENARIO.yaml",
                   help="name the brakes of this configuration (default: the shipped crane)")
    p.add_argument("--page", action="store_true",
                   help="the whole docs page (docs/fieldbus-io-map.md)")
    p.set_defaults(func=run)
