#!/usr/bin/env python3
"""Write the generated parts of docs/configuration.md and docs/node.md from the schema.

    .venv/bin/python tools/gen_config_docs.py           # rewrite the generated blocks
    .venv/bin/python tools/gen_config_docs.py --check   # exit 1 if a page is out of date

The key reference of docs/configuration.md (every key with its type, unit, default, allowed
range, when a running node applies it, and its description) comes from
``crane_brake_sim.model.parameters.SCHEMA`` and ``BRAKE_FIELDS``; defaults that the schema
leaves to the configuration file come from the shipped ``config/crane_32t.yaml``. The list at
the end of docs/node.md is every configuration key the node declares as a parameter with the
shipped configuration. Each generated block sits between a ``<!-- BEGIN generated: ... -->``
and an ``<!-- END generated: ... -->`` line; the text around it is written by hand.
``test/test_docs.py`` fails when a block differs from what this script writes.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from crane_brake_sim.model.actions import BRAKE_FAULT_SETTINGS  # noqa: E402
from crane_brake_sim.model.parameters import (BRAKE_FIELDS, SCHEMA, Field,  # noqa: E402
                                              load_config)

CONFIGURATION_PAGE = ROOT / "docs" / "configuration.md"
NODE_PAGE = ROOT / "docs" / "node.md"
KEYS_BLOCK = "configuration keys"
NODE_BLOCK = "node parameters"

# unit of a key from the end of its name (the unit is part of every key's name), longest first
_UNIT_SUFFIXES = (
    ("_Nm_per_rad", "N m/rad"), ("_rpm_per_s", "rpm/s"), ("_rad_s", "rad/s"),
    ("_m_s2", "m/s²"), ("_kgm2", "kg m²"), ("_m4", "m⁴"), ("_Nm", "N m"), ("_Pa", "Pa"),
    ("_hz", "Hz"), ("_mb", "MB"), ("_rpm", "rpm"), ("_kg", "kg"), ("_N", "N"), ("_s", "s"),
    ("_m", "m"),
)
# the part of the key's name that carries the unit, for keys whose last part is a body name
_UNIT_PARENTS = {"inertia_kgm2": "kg m²", "stiffness_Nm_per_rad": "N m/rad"}

# sections of the key reference: (title, key prefix); a key goes to the first that matches
_SECTIONS = (
    ("Crane: girders", "crane.girder."),
    ("Crane: trolley", "crane.trolley."),
    ("Crane: drivetrain (drum-referred)", "crane.drivetrain."),
    ("Crane: rope and drum", "crane.rope."),
    ("Brakes (`brakes.<brake>.*`, one set per brake)", "brakes."),
    ("Sensors", "sensors."),
    ("Stop category and drive", "drive."),
    ("Simulation (batch runs)", "simulation."),
    ("Outcome limits", "safety."),
    ("Operating point, node and recording", ""),
)
_TOP_LEVEL_ORDER_HINT = {"stop_category": "Stop category and drive"}


def unit_of(key: str) -> str:
    """The unit of a key ("1" for a dimensionless number, "" for text and true/false)."""
    parts = key.split(".")
    if len(parts) >= 2 and parts[-2] in _UNIT_PARENTS:
        return _UNIT_PARENTS[parts[-2]]
    for suffix, unit in _UNIT_SUFFIXES:
        if parts[-1].endswith(suffix):
            return unit
    return ""


def _number(x: Any) -> str:
    """A value as the YAML files write it: 27, 0.04, 2.6e9, true."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, float)):
        if float(x).is_integer() and abs(x) < 1e6:
            return str(int(x))
        text = f"{x:g}"
        return text.replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")
    return str(x)


def allowed(field: Field) -> str:
    """The allowed values in interval notation."""
    if field.choices is not None:
        return ", ".join(f"`{c}`" for c in field.choices)
    if field.kind is bool:
        return "true, false"
    if field.kind is str:
        return "text"
    show = (lambda v: str(int(v))) if field.kind is int else _number
    lo = "−∞" if field.minimum is None else show(field.minimum)
    hi = "∞" if field.maximum is None else show(field.maximum)
    left = "(" if field.minimum is None or field.exclusive_minimum else "["
    right = ")" if field.maximum is None else "]"
    kind = "integer " if field.kind is int else ""
    return f"{kind}{left}{lo}, {hi}{right}"


def applies(key: str, field: Field) -> str:
    """When a running node applies a change of the key."""
    setting = key.rsplit(".", 1)[-1]
    if key.startswith("brakes.") and setting in BRAKE_FAULT_SETTINGS:
        return "current run, at once"
    return "at once" if field.live else "next reset"


def _type_name(field: Field) -> str:
    return {float: "float", int: "int", bool: "bool", str: "string"}[field.kind]


def _section_of(key: str) -> str:
    if key in _TOP_LEVEL_ORDER_HINT:
        return _TOP_LEVEL_ORDER_HINT[key]
    for title, prefix in _SECTIONS:
        if key.startswith(prefix):
            return title
    raise AssertionError(key)


def _escape(text: str) -> str:
    return text.replace("|", "\\|")


def key_rows() -> dict[str, list[tuple[str, Field]]]:
    """{section title: [(key as documented, schema field)]} in schema order."""
    rows: dict[str, list[tuple[str, Field]]] = {title: [] for title, _ in _SECTIONS}
    for key, field in SCHEMA.items():
        rows[_section_of(key)].append((key, field))
    for setting, field in BRAKE_FIELDS.items():
        key = f"brakes.<brake>.{setting}"
        rows[_section_of(key)].append((key, field))
    return {title: r for title, r in rows.items() if r}


def render_keys() -> str:
    """The key reference of docs/configuration.md."""
    shipped = dict(load_config().values)
    first_brake = sorted({k.split(".")[1] for k in shipped if k.startswith("brakes.")})
    lines = []
    for title, rows in key_rows().items():
        lines += [f"### {title}", "",
                  "| key | type | unit | default | allowed | applies | description |",
                  "|---|---|---|---|---|---|---|"]
        for key, field in rows:
            if key.startswith("brakes.<brake>."):
                values = {shipped.get(f"brakes.{b}.{key.rsplit('.', 1)[-1]}") for b in first_brake}
                default = values.pop() if len(values) == 1 else None
                if default is None:
                    default_text = ", ".join(
                        f"{b}: {_number(shipped[f'brakes.{b}.' + key.rsplit('.', 1)[-1]])}"
                        for b in first_brake)
                else:
                    default_text = _number(default)
            elif field.default is not None:
                default_text = _number(field.default)
            elif key in shipped:
                default_text = _number(shipped[key])
            else:
                default_text = "—"
            if default_text not in ("—",) and field.kind is str and field.choices is None:
                default_text = f"`{default_text}`"
            required = "" if field.required else " (optional)"
            lines.append(
                f"| `{key}`{required} | {_type_name(field)} | {unit_of(key) or '—'} "
                f"| {default_text} | {allowed(field)} | {applies(key, field)} "
                f"| {_escape(field.description)} |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def render_node_parameters() -> str:
    """Every configuration key the node declares with the shipped configuration."""
    keys = sorted(load_config().values)
    groups: dict[str, list[str]] = {}
    for key in keys:
        head = key.split(".")[0] if "." in key else "(top level)"
        if head in ("crane", "brakes", "sensors") and key.count(".") >= 2:
            head = ".".join(key.split(".")[:2])
        groups.setdefault(head, []).append(key)
    lines = []
    for head, names in groups.items():
        lines.append(f"* {head}: " + ", ".join(f"`{n}`" for n in names))
    return "\n".join(lines) + "\n"


def replace_block(text: str, name: str, body: str, path: Path) -> str:
    """``text`` with the generated block ``name`` replaced by ``body``."""
    begin = f"<!-- BEGIN generated: {name}"
    end = f"<!-- END generated: {name}"
    try:
        i = text.index(begin)
        i = text.index("\n", i) + 1
        j = text.index(end, i)
    except ValueError:
        raise SystemExit(f"{path}: no generated block {name!r} (BEGIN / END lines)") from None
    return text[:i] + body + text[j:]


def generated_pages() -> dict[Path, str]:
    """{page: its text with every generated block as this script writes it}."""
    out = {}
    for path, name, render in ((CONFIGURATION_PAGE, KEYS_BLOCK, render_keys),
                               (NODE_PAGE, NODE_BLOCK, render_node_parameters)):
        out[path] = replace_block(path.read_text(encoding="utf-8"), name, render(), path)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if a page differs from the schema")
    args = parser.parse_args(argv)
    stale = []
    for path, text in generated_pages().items():
        if path.read_text(encoding="utf-8") != text:
            stale.append(path)
            if not args.check:
                path.write_text(text, encoding="utf-8")
    for path in stale:
        print(f"{path.relative_to(ROOT)}: {'out of date' if args.check else 'rewritten'}")
    return 1 if (stale and args.check) else 0


if __name__ == "__main__":
    sys.exit(main())
