"""Bad-configuration probes of issue 10 (items 10 and 11), on real files, with bounded time.

Each probe writes real YAML (or binary) files to a temporary directory and runs the real
loader or the real ``crane-brake-sim`` command line (in this process, or as a subprocess where
the exit status and stderr of the process are the point). No probe simulates more than a
fraction of a second of braking; the ones that must not run at all are refused before the
model starts. The node's side of the same probes (it loads the same files) is in
``test_node_config_probes.py``.
"""
from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from crane_brake_sim.cli import common
from cli_runner import cli  # noqa: E402
from crane_brake_sim.model.parameters import (ConfigError, config_dir, limit_switch_at_start,
                                              load_config)
from crane_brake_sim.numerics.simulator import BrakingSimulator

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = config_dir() / "scenarios"
SUBPROCESS_TIMEOUT_S = 120   # a probe that hangs fails instead of blocking the suite
ADDRESS_SPACE_LIMIT = 4 * 2**30


def _limit_address_space():
    # a probe of a run too big for memory must fail inside its own process (MemoryError) if
    # the check under test is missing, not take the shared machine's memory
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_LIMIT, ADDRESS_SPACE_LIMIT))


def cli_subprocess(*argv, cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [
        p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["OPENBLAS_NUM_THREADS"] = "1"  # each BLAS thread reserves address space
    return subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", *map(str, argv)],
                          capture_output=True, text=True, env=env, cwd=cwd,
                          timeout=SUBPROCESS_TIMEOUT_S, preexec_fn=_limit_address_space)


def error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    return lines[0]


# --------------------------------------------------------------------------- extends: cycle

def test_extends_cycle_is_a_config_error_naming_the_files(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("extends: b.yaml\nmotor_speed_rpm: 100.0\n")
    b.write_text("extends: a.yaml\npayload_mass_kg: 1000.0\n")
    with pytest.raises(ConfigError) as err:
        load_config(a)
    text = str(err.value)
    assert "cycle of extends" in text
    assert f"{a.resolve()} -> {b.resolve()} -> {a.resolve()}" in text


def test_a_file_extending_itself_is_refused(tmp_path):
    me = tmp_path / "me.yaml"
    me.write_text("extends: ./me.yaml\n")
    with pytest.raises(ConfigError, match=r"cycle of extends .*me\.yaml -> .*me\.yaml"):
        load_config(me)


def test_extends_cycle_on_the_command_line_exits_2_with_one_line(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: c.yaml\n")
    (tmp_path / "c.yaml").write_text("extends: a.yaml\n")
    proc = cli_subprocess("simulate", "a.yaml", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    line = error_line(proc.stderr)
    assert "cycle of extends" in line and "RecursionError" not in proc.stderr
    for name in ("a.yaml", "b.yaml", "c.yaml"):
        assert name in line


def test_a_chain_of_extends_that_ends_still_loads(tmp_path):
    (tmp_path / "base.yaml").write_text(f"extends: {config_dir() / 'crane_32t.yaml'}\n"
                                        "payload_mass_kg: 24612.0\n")
    (tmp_path / "top.yaml").write_text("extends: base.yaml\nrope_length_m: 5.0\n")
    cfg = load_config(tmp_path / "top.yaml")
    assert (cfg.payload_mass_kg, cfg.rope_length_m) == (24612.0, 5.0)


# --------------------------------------------------------------------------- duplicate keys

def test_duplicate_top_level_key_is_refused_with_file_and_lines(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("motor_speed_rpm: 712.0\nrope_length_m: 5.0\nmotor_speed_rpm: -712.0\n")
    with pytest.raises(ConfigError) as err:
        load_config(f)
    assert str(err.value).startswith(f"{f}:3: key 'motor_speed_rpm' given twice (first at "
                                     "line 1)")


def test_duplicate_nested_key_is_refused(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("brakes:\n  brake4:\n    delay_s: 0.1\n    ramp_s: 0.2\n    delay_s: 0.3\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml:5: key 'delay_s' given twice \(first at "
                                          r"line 3\)"):
        load_config(f)


def test_the_same_key_dotted_and_nested_is_refused(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("brakes.brake4.delay_s: 0.1\nbrakes:\n  brake4:\n    delay_s: 0.3\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml: brakes\.brake4\.delay_s: given twice"):
        load_config(f)


def test_same_key_in_different_mappings_is_fine(tmp_path):
    f = tmp_path / "ok.yaml"
    f.write_text("brakes:\n  brake4:\n    delay_s: 0.1\n  brake6:\n    delay_s: 0.3\n")
    cfg = load_config(f)
    assert cfg.values["brakes.brake4.delay_s"] == 0.1
    assert cfg.values["brakes.brake6.delay_s"] == 0.3


def test_duplicate_key_on_the_command_line(tmp_path, capsys):
    f = tmp_path / "dup.yaml"
    f.write_text("payload_mass_kg: 32816.0\npayload_mass_kg: 3281.6\n")
    rc, _, err = cli(capsys, "simulate", f)
    assert rc == 2
    assert "dup.yaml:2: key 'payload_mass_kg' given twice" in error_line(err)


# --------------------------------------------------------------------------- binary files

def test_binary_scenario_file_is_refused_naming_the_file(tmp_path, capsys):
    f = tmp_path / "scenario.yaml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    with pytest.raises(ConfigError, match=r"scenario\.yaml: not a text file \(byte 0x89 at "
                                          r"offset 0"):
        load_config(f)
    rc, _, err = cli(capsys, "simulate", f)
    assert rc == 2 and f"{f}: not a text file" in error_line(err)


def test_binary_file_as_a_base_names_the_base(tmp_path):
    (tmp_path / "base.bin").write_bytes(b"\x00\xff\xfe" * 100)
    (tmp_path / "top.yaml").write_text("extends: base.bin\n")
    with pytest.raises(ConfigError, match=r"base\.bin: not a text file"):
        load_config(tmp_path / "top.yaml")


# --------------------------------------------------------------------------- --tolerance-*

@pytest.mark.parametrize("option", ["--tolerance-torque", "--tolerance-force",
                                    "--tolerance-moment"])
@pytest.mark.parametrize("value", ["-1", "nan", "inf", "-inf", "abc"])
def test_bad_tolerance_exits_2_before_reading_the_file(option, value, tmp_path, capsys):
    # the file does not exist: the option is refused first, so no run is compared
    rc, out, err = cli(capsys, "simulate", "--from", tmp_path / "run.mcap", f"{option}={value}")
    assert rc == 2, out + err
    line = error_line(err)
    assert option in line and repr(value) in line and ">= 0" in line


def test_zero_tolerance_is_allowed():
    assert common.tolerance_value("0") == 0.0
    assert common.tolerance_value("1e-9") == 1e-9


# --------------------------------------------------------------------------- memory

def test_memory_estimate_is_per_sample_and_counts_brakes():
    cfg = load_config()
    n = common.run_samples(cfg)
    sim = cfg.simulation
    assert n == math.ceil((sim.pre_stop_s + sim.duration_s) * sim.sample_rate_hz) + 1
    one = common.estimated_run_memory_bytes(cfg)
    assert 600 < one / n < 1200   # measured peak: 0.78 kB per sample (see cli/common.py)
    longer = cfg.with_overrides({"simulation.duration_s": 2 * sim.duration_s})
    assert common.estimated_run_memory_bytes(longer) > 1.9 * one
    fewer = cfg.with_overrides({"brakes.brake6.failed": True})  # still two brakes recorded
    assert common.estimated_run_memory_bytes(fewer) == one


def test_an_hour_at_5_khz_is_refused_on_a_machine_with_8_gb(tmp_path):
    cfg = load_config(overrides={"simulation.duration_s": 3600.0})
    with pytest.raises(common.CliError) as err:
        common.check_run_memory(cfg, available=8 * 10**9)
    text = str(err.value)
    assert "the run needs about 15.3 GB of memory (18,000,001 samples" in text
    assert "6.4 GB it may use" in text and "--duration" in text
    common.check_run_memory(cfg, available=64 * 10**9)  # fits: no error
    common.check_run_memory(load_config(), available=8 * 10**9)


def test_a_run_that_cannot_fit_anywhere_exits_2_with_the_number(tmp_path):
    proc = cli_subprocess("simulate", "--duration", "3600", "--set",
                          "simulation.sample_rate_hz=1e6", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr[-2000:]
    line = error_line(proc.stderr)
    assert "the run needs about 3.06 TB of memory (3,600,000,001 samples" in line
    assert "MemoryError" not in proc.stderr


# --------------------------------------------------------------------------- disk full

# The outputs below are links in tmp_path to /dev/full and /dev/null, never the device paths
# themselves: a CLI without the fix renames its temporary file over the output path, which for
# a root user would replace the device node of the whole machine; over a link it only replaces
# the link.

def test_disk_full_on_out_names_the_file(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    out.symlink_to("/dev/full")
    rc, _, err = cli(capsys, "simulate", "--duration", "0.05", "-q", "--out", out,
                     "--json", tmp_path / "s.json")
    assert rc == 2
    assert f"{out}: cannot write (No space left on device)" in error_line(err)
    assert not (tmp_path / "s.json").exists()
    assert out.is_symlink() and out.is_char_device()  # written through, not renamed over
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]  # no temporary files left


def test_disk_full_on_a_regular_output_names_the_output_not_the_temporary(tmp_path, capsys):
    final = tmp_path / "summary.json"
    # the temporary file this process will write first is a link to a full disk
    (tmp_path / f".summary.json.tmp-{os.getpid()}-0").symlink_to("/dev/full")
    rc, _, err = cli(capsys, "simulate", "--duration", "0.05", "-q", "--json", final)
    assert rc == 2
    line = error_line(err)
    assert f"{final}: cannot write (No space left on device)" in line
    assert ".tmp-" not in line and not final.exists()


def test_special_file_outputs_are_written_in_place(tmp_path, capsys):
    sink = tmp_path / "summary.json"
    sink.symlink_to("/dev/null")
    rc, _, err = cli(capsys, "simulate", "--duration", "0.05", "-q", "--json", sink)
    assert rc == 0, err
    assert sink.is_symlink() and sink.is_char_device()
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


# --------------------------------------------------------------------------- limit switch

def test_scenario_a_starts_at_the_upper_limit_switch():
    why = limit_switch_at_start(load_config(SCENARIOS / "scenario_a.yaml"))
    assert "rope_length_m = 2 m" in why and "upper limit switch" in why and "hoisting" in why


def test_lowering_at_the_lower_limit_is_flagged_and_moving_away_is_not():
    assert "lower limit switch" in limit_switch_at_start(load_config(overrides={
        "rope_length_m": 43.0, "motor_speed_rpm": -356.0}))
    assert limit_switch_at_start(load_config(SCENARIOS / "scenario_b.yaml")) == ""
    assert limit_switch_at_start(load_config(SCENARIOS / "long_rope.yaml")) == ""  # hoisting
    assert limit_switch_at_start(load_config(overrides={"rope_length_m": 1.5})) != ""
    assert limit_switch_at_start(load_config(overrides={"motor_speed_rpm": 0.0,
                                                        "rope_length_m": 2.0})) == ""


@pytest.mark.parametrize("name, limit_m, within_s", [
    ("node_hoist_to_upper_limit", 2.0, (5.0, 15.0)),
    ("node_lower_to_lower_limit", 43.0, (5.0, 15.0)),
])
def test_node_scenarios_run_into_the_limit_switch(name, limit_m, within_s):
    cfg = load_config(SCENARIOS / f"{name}.yaml")
    assert limit_switch_at_start(cfg) == ""
    sim = BrakingSimulator(cfg, sample_rate_hz=100.0, start_time_s=0.0)
    tel = sim.advance_to(within_s[1] + 0.3)
    stops = [e for e in sim.events if e.kind == "limit_switch"]
    assert len(stops) == 1 and within_s[0] < stops[0].time_s < within_s[1]
    k = int(round(stops[0].time_s * 100.0))
    assert tel.rope_length_m[k] == pytest.approx(limit_m, abs=0.02)


def test_node_scenario_lowering_from_the_upper_limit_is_not_stopped_by_it():
    cfg = load_config(SCENARIOS / "node_lower_from_upper_limit.yaml")
    assert limit_switch_at_start(cfg) == "" and cfg.rope_length_m == 2.0
    sim = BrakingSimulator(cfg, sample_rate_hz=100.0, start_time_s=0.0)
    sim.advance_to(30.0)
    assert not [e for e in sim.events if e.kind == "limit_switch"]
