"""The fieldbus I/O map: one table, no overlapping addresses, the CLI and the docs page."""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from crane_brake_sim.cli.main import main
from crane_brake_sim.fieldbus.io_format import docs_page
from crane_brake_sim.fieldbus.io_map import (MAX_BRAKES, TYPE_LIMITS, io_map, owned_parts)
from crane_brake_sim.fieldbus.registers import pack, unpack

DOCS = Path(__file__).resolve().parents[1] / "docs" / "fieldbus-io-map.md"


def test_docs_page_is_generated_from_the_map():
    assert DOCS.read_text() == docs_page(io_map()), (
        "docs/fieldbus-io-map.md is out of date: crane-brake-sim io-map --page > "
        "docs/fieldbus-io-map.md")


@pytest.mark.parametrize("n", range(1, MAX_BRAKES + 1))
def test_addresses_do_not_overlap_and_do_not_move(n):
    signals = io_map([f"b{i}" for i in range(n)])
    used: dict[tuple[str, int], str] = {}
    for s in signals:
        for a in range(s.address, s.address + s.registers):
            assert (s.table, a) not in used, f"{s.name} overlaps {used[(s.table, a)]}"
            used[(s.table, a)] = s.name
        lo, hi = TYPE_LIMITS[s.type]
        assert s.low >= lo * s.scale - 1e-9 and s.high <= hi * s.scale + 1e-9, s.name
        assert (s.direction == "in") == (s.table in ("discrete_input", "input_register"))
    full = {s.name: (s.table, s.address) for s in io_map([f"b{i}" for i in range(MAX_BRAKES)])}
    for s in signals:  # a brake more does not move any address
        assert full[s.name] == (s.table, s.address)


def test_the_map_has_what_the_issue_lists():
    names = {s.name for s in io_map()}
    for name in ("motor_encoder_counts", "drum_encoder_counts", "motor_speed", "drum_speed",
                 "load_cell", "hook_position", "brake_1_lifted", "brake_2_lifted", "phase",
                 "outcome", "stop_latched", "stop_source", "sim_time", "sample_index",
                 "heartbeat_echo", "stop_channel", "brake_1_release", "brake_2_release",
                 "drive_enable", "speed_setpoint", "reset_request", "heartbeat"):
        assert name in names
    with pytest.raises(ValueError, match="1..4 brakes"):
        io_map([f"b{i}" for i in range(MAX_BRAKES + 1)])


@pytest.mark.parametrize("order", ["big", "little"])
def test_32_bit_values_in_two_registers(order):
    sig = {s.name: s for s in io_map()}["motor_encoder_counts"]
    for raw in (0, 1, -1, 2**31 - 1, -2**31, 123456789):
        words = pack(sig, raw, order)
        assert len(words) == 2 and all(0 <= w <= 0xFFFF for w in words)
        assert unpack(sig, words, order) == raw
    assert pack(sig, 0x12345678, "big") == [0x1234, 0x5678]
    assert pack(sig, 0x12345678, "little") == [0x5678, 0x1234]
    speed = {s.name: s for s in io_map()}["speed_setpoint"]
    assert pack(speed, -1, order) == [0xFFFF] and unpack(speed, [0xFFFF], order) == -1


def test_ownership_choices():
    assert owned_parts("stop") == {"stop"}
    assert owned_parts(" stop, brakes ,drive") == {"stop", "brakes", "drive"}
    with pytest.raises(ValueError, match="fieldbus.owns = 'brakes': must be one of"):
        owned_parts("brakes")


def test_cli_formats(capsys):
    assert main(["io-map", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {d["name"] for d in data} == {s.name for s in io_map()}
    assert main(["io-map", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["name"] for r in rows] == [s.name for s in io_map()]
    assert {r["address"] for r in rows if r["name"] == "heartbeat"} == {"0"}
    assert main(["io-map"]) == 0
    assert "| 0 | `stop_channel` |" in capsys.readouterr().out


def test_cli_names_the_brakes_of_a_config(tmp_path, capsys):
    cfg = tmp_path / "one.yaml"
    cfg.write_text("brakes:\n  brake3: {body: J3, capacity_Nm: 630.0, delay_s: 0.2, "
                   "ramp_s: 0.1, failed: false, capacity_factor: 1.0}\n")
    assert main(["io-map", "--format", "json", "--config", str(cfg)]) == 0
    names = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    assert "brake_3_release" in names and "brake_4_release" not in names
    assert any("(brake3)" in names[f"brake_{i}_release"]["description"] for i in (1, 2, 3))
