"""crane-brake-sim simulate / report / simulate --from, run metadata, error exits.

Most commands run in-process through ``main(argv)`` (fast); a few run as a subprocess
(``python -m crane_brake_sim.cli``) to check the real exit status and the one-line errors.
The tables are checked against the model's own results computed here with the same
configuration; MCAP files are read back with the independent reader (mcap + mcap_ros2).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # the package is not installed in the venv
    sys.path.insert(0, str(REPO_ROOT))

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from crane_brake_sim.cli import export  # noqa: E402
from crane_brake_sim.cli.main import main  # noqa: E402
from cli_runner import cli  # noqa: E402
from crane_brake_sim.model.parameters import load_config  # noqa: E402
from crane_brake_sim.model.telemetry import Telemetry  # noqa: E402
from crane_brake_sim.numerics.batch import SimulationResult, simulate  # noqa: E402
from crane_brake_sim.numerics.simulator import BrakingSimulator  # noqa: E402
from crane_brake_sim.recording import run_metadata as RM  # noqa: E402
from crane_brake_sim.recording.mcap_ros2 import Ros2McapWriter  # noqa: E402
from crane_brake_sim.ros import messages as M  # noqa: E402

SCENARIOS = REPO_ROOT / "config" / "scenarios"
ISSUE_KEYS = ("braking_time_s", "braking_distance_m", "peak_rope_force_N", "friction_work_J",
              "final_brake_torque_Nm", "peak_shaft_torque_Nm", "min_shaft_torque_Nm",
              "stick_slip_transitions", "reversed_before_stop", "simulated_time_s")
PER_BRAKE = ("friction_work_J", "final_brake_torque_Nm", "stick_slip_transitions")
PER_SHAFT = ("peak_shaft_torque_Nm", "min_shaft_torque_Nm")


def cli_subprocess(*argv, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + [
        p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", *map(str, argv)],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=120)


def error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(lines) == 1, err
    return lines[0]


def files_in(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """simulate --out/--json of a short run with steady motion before the stop (1 kHz)."""
    d = tmp_path_factory.mktemp("recorded")
    argv = ["simulate", str(SCENARIOS / "scenario_b.yaml"), "--duration", "1.2",
            "--set", "simulation.sample_rate_hz=1000", "--set", "simulation.pre_stop_s=0.05",
            "--set", "rope_length_m=20", "--out", d / "run.mcap", "--json", d / "run.json",
            "--csv", d / "csv", "--plot", d / "plots", "-q"]
    rc = main([str(a) for a in argv])
    assert rc == 0
    config = load_config(SCENARIOS / "scenario_b.yaml", overrides={
        "simulation.duration_s": 1.2, "simulation.sample_rate_hz": 1000.0,
        "simulation.pre_stop_s": 0.05, "rope_length_m": 20.0})
    return d, config, simulate(config)


# --------------------------------------------------------------------------- simulate

def test_simulate_default_is_the_shipped_config_and_json_matches_model(tmp_path, capsys):
    out = tmp_path / "summary.json"
    rc, stdout, err = cli(capsys, "simulate", "--duration", "0.6", "--json", out)
    assert rc == 0, err
    data = json.loads(out.read_text())
    model = simulate(load_config(overrides={"simulation.duration_s": 0.6})).summary
    for key in ISSUE_KEYS:
        assert key in data, key
        assert data[key] == model[key], key
    for key in PER_BRAKE:
        assert set(data[key]) == {"brake4", "brake6"}
    for key in PER_SHAFT:
        assert set(data[key]) == {"ts2", "ts3", "ts4", "ts5"}
    assert isinstance(data["reversed_before_stop"], bool)
    assert data["simulated_time_s"] == pytest.approx(0.6)
    # per-brake dicts added by the CLI agree with the flat keys
    for name in ("brake4", "brake6"):
        b = data["brakes"][name]
        assert b["friction_work_J"] == data["friction_work_J"][name]
        assert b["final_torque_Nm"] == data["final_brake_torque_Nm"][name]
    shipped = load_config()                                          # crane_32t.yaml
    for key in ("motor_speed_rpm", "payload_mass_kg", "trolley_position_m", "rope_length_m"):
        assert data["operating_point"][key] == shipped.values[key], key
    assert data["scenario"].endswith("crane_32t.yaml")
    # the printed table shows the same figures
    assert "braking time" in stdout and f"{model['braking_time_s']:.6g}" in stdout
    assert f"{model['peak_rope_force_N']:.6g}" in stdout
    for name, value in model["peak_shaft_torque_Nm"].items():
        line = next(ln for ln in stdout.splitlines() if ln.startswith(name + " "))
        assert f"{value:.6g}" in line
    for name, value in model["friction_work_J"].items():
        line = next(ln for ln in stdout.splitlines() if ln.startswith(name))
        assert f"{value:.6g}" in line
    assert "faster than real time" in err


def test_simulate_scenario_with_set(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc, stdout, err = cli(capsys, "simulate", SCENARIOS / "scenario_b.yaml",
                          "--set", "brakes.brake4.failed=true", "--set", "rope_length_m=10",
                          "--duration", "0.5", "--json", out, "-q")
    assert rc == 0, err
    data = json.loads(out.read_text())
    model = simulate(load_config(SCENARIOS / "scenario_b.yaml", overrides={
        "brakes.brake4.failed": True, "rope_length_m": 10.0,
        "simulation.duration_s": 0.5})).summary
    for key in ISSUE_KEYS:
        assert data[key] == model[key], key
    assert data["brakes"]["brake4"]["failed"] is True
    assert data["friction_work_J"]["brake4"] == 0.0
    assert data["operating_point"]["motor_speed_rpm"] == -712.0
    assert "brake4 (failed)" in stdout
    assert "not held" in stdout and "warning" in err  # 0.5 s is too short with one brake


def test_simulate_outputs(recorded):
    d, config, model = recorded
    assert files_in(d) == ["csv", "csv/events.csv", "csv/summary.csv", "csv/telemetry.csv",
                           "plots", "plots/brake_torques.png", "plots/girder_moment.png",
                           "plots/rope_force.png", "plots/shaft_torques.png", "run.json",
                           "run.mcap"]
    for png in (d / "plots").iterdir():
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # CSV telemetry: one row per sample, the model's values
    tel = model.telemetry
    header = (d / "csv" / "telemetry.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(d / "csv" / "telemetry.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(tel), len(header))
    np.testing.assert_array_equal(data[:, header.index("time_s")], tel.time_s)
    np.testing.assert_array_equal(data[:, header.index("shaft_torque_Nm.ts3")],
                                  tel.shaft_torque_Nm[:, 1])
    np.testing.assert_array_equal(data[:, header.index("rope_force_N")], tel.rope_force_N)
    events = (d / "csv" / "events.csv").read_text().splitlines()
    assert len(events) == 1 + len(model.events)


def read_mcap(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        messages = [(ch.topic, schema.name, msg.log_time, dec)
                    for schema, ch, msg, dec in reader.iter_decoded_messages()]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, messages, metadata


def test_mcap_has_the_node_topics_types_frames_and_qos(recorded):
    d, config, model = recorded
    summary, messages, metadata = read_mcap(d / "run.mcap")
    topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    expected = {f"/crane/{t}": typ for t, (_, typ) in M.TOPICS.items()}
    expected[f"/crane/{M.EMERGENCY_STOP_TOPIC}"] = M.EMERGENCY_STOP_TYPE
    assert topics == expected
    # QoS as the node offers them
    from crane_brake_sim.recording.mcap_ros2 import offered_qos_profiles_yaml
    from crane_brake_sim.ros import topics as N

    qos = {ch.topic: ch.metadata["offered_qos_profiles"] for ch in summary.channels.values()}
    for t in M.SAMPLE_TOPICS:
        assert qos[f"/crane/{t}"] == offered_qos_profiles_yaml(N.TELEMETRY_QOS)
    assert qos["/crane/status"] == offered_qos_profiles_yaml(N.STATUS_QOS)
    assert qos["/crane/emergency_stop"] == offered_qos_profiles_yaml(N.STOP_QOS)
    assert {t.split("/")[1] for t in topics} == {N.DEFAULT_NAMESPACE}  # the node's namespace
    # one message per sample on each telemetry topic, frames as in messages.py
    tel = model.telemetry
    counts = {}
    frames = {}
    for topic, _, _, msg in messages:
        counts[topic] = counts.get(topic, 0) + 1
        if hasattr(msg, "header") and topic != "/crane/status":
            frames.setdefault(topic, msg.header.frame_id)
    for t in M.SAMPLE_TOPICS:
        assert counts[f"/crane/{t}"] == len(tel)
    assert frames["/crane/shaft_torques"] == M.FRAME_DRIVETRAIN
    assert frames["/crane/rope_force"] == M.FRAME_HOOK
    assert frames["/crane/girder_moment"] == M.FRAME_GIRDER
    assert counts["/crane/status"] >= 1.2 * config.status_rate_hz
    assert counts["/crane/emergency_stop"] == 1
    # metadata: the agreed run metadata
    assert metadata[RM.PARAMETERS_RECORD]["format"] == RM.PARAMETERS_FORMAT
    meta = RM.read_run_metadata(metadata)
    assert meta.parameters == dict(config.values)
    assert meta.stop_time_s == tel.stop_time_s
    assert meta.sample_rate_hz == 1000.0 and meta.start_time_s == -0.05
    assert float(meta.run_extra["duration_s"]) == pytest.approx(1.2, abs=1e-9)
    assert "braking_summary" in metadata


def test_mcap_of_a_run_until_held_records_the_time_it_ran(tmp_path, capsys):
    out = tmp_path / "a.mcap"
    rc, _, err = cli(capsys, "simulate", SCENARIOS / "scenario_a.yaml", "--set",
                     "simulation.sample_rate_hz=1000", "--out", out, "--json",
                     tmp_path / "a.json", "-q")
    assert rc == 0, err
    meta = RM.read_run_metadata(out)
    data = json.loads((tmp_path / "a.json").read_text())
    ran = float(meta.run_extra["duration_s"])
    held = data["braking_time_s"]
    # held + the settle time, not the configured 2 s
    assert ran == pytest.approx(held + 1.0, abs=2e-3), (ran, held)


# --------------------------------------------------------------------------- report

def test_report_matches_model(recorded, capsys, tmp_path):
    d, config, model = recorded
    out = tmp_path / "report.json"
    plots = tmp_path / "rp"
    rc, stdout, err = cli(capsys, "report", d / "run.mcap", "--json", out, "--plot", plots)
    assert rc == 0, err
    data = json.loads(out.read_text())
    s = model.summary
    # from the decoded samples: the model's final values exactly; its peaks are located
    # exactly between the samples, so the recorded samples' peaks are at most those, and
    # close at 1 kHz (the largest drivetrain frequency is 235 Hz)
    # (the samples at the stop instant are the steady motion's, a rounding off the model's)
    assert data["final_brake_torque_Nm"] == s["final_brake_torque_Nm"]
    for key in ("peak_rope_force_N", "peak_girder_moment_Nm"):
        assert s[key] * (1 - 1e-3) <= data[key] <= s[key] * (1 + 1e-12), key
    for name, peak in s["peak_shaft_torque_Nm"].items():
        span = peak - s["min_shaft_torque_Nm"][name]
        assert peak - 0.05 * span <= data["peak_shaft_torque_Nm"][name] <= peak + 1e-9 * span, name
        low = s["min_shaft_torque_Nm"][name]
        assert low - 1e-9 * span <= data["min_shaft_torque_Nm"][name] <= low + 0.05 * span, name
    stored = data["stored_summary"]
    assert float(stored["peak_rope_force_N"]) == pytest.approx(s["peak_rope_force_N"], rel=1e-12)
    # friction work integrated from the samples (trapezoid at 1 kHz)
    for name, work in s["friction_work_J"].items():
        assert data["friction_work_J"][name] == pytest.approx(work, rel=2e-3)
    # braking time/distance stored by the producer, and estimated from samples to one sample
    assert data["braking_time_s"] == s["braking_time_s"]
    assert data["braking_distance_m"] == pytest.approx(s["braking_distance_m"], rel=1e-12)
    assert abs(data["braking_time_estimate_s"] - s["braking_time_s"]) <= 1.001e-3
    assert data["stick_slip_transitions"] == s["stick_slip_transitions"]
    assert sorted(p.name for p in plots.iterdir()) == [
        "brake_torques.png", "girder_moment.png", "rope_force.png", "shaft_torques.png"]
    assert f"{s['peak_rope_force_N']:.6g}" in stdout
    assert "stored (braking_summary metadata)" in stdout


def test_report_default_plot_dir_and_truncated_file(recorded, capsys, tmp_path):
    d, config, model = recorded
    data = (d / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rc, stdout, err = cli(capsys, "report", cut)
    assert rc == 0, err
    assert "not finished" in err
    assert (tmp_path / "cut_plots" / "shaft_torques.png").is_file()
    # the truncated run still re-runs (its samples are a prefix of the run)
    rc, stdout, err = cli(capsys, "simulate", "--from", cut)
    assert rc == 0, stdout + err


# --------------------------------------------------------------------------- --from

def test_from_reproduces_own_recording_exactly(recorded, capsys, tmp_path):
    d, config, model = recorded
    out = tmp_path / "replay.json"
    rc, stdout, err = cli(capsys, "simulate", "--from", d / "run.mcap", "--json", out)
    assert rc == 0, stdout + err
    data = json.loads(out.read_text())["replay"]
    assert data["within_tolerance"] is True
    assert data["samples"] == len(model.telemetry)
    channels = {r["channel"]: r for r in data["channels"]}
    for name in ("shaft torque ts2", "shaft torque ts5", "brake torque brake4",
                 "brake torque brake6", "rope force", "girder moment"):
        assert channels[name]["max_abs_diff"] == 0.0, name
    assert "reproduced within the tolerance" in stdout


def _node_like_recording(path: Path, config, stop_s: float, end_s: float, origin_ns: int):
    """A recording made the way brake_sim_node makes one: the model stepped tick by tick (1 ms)
    up to the stop, the stop applied at an arbitrary instant, then advanced in look-ahead chunks
    of growing size; stamps origin_ns + round(t * 1e9); the node's run metadata (parameters
    when the run starts, a run record when the stop is applied and a final one at the end)."""
    rate = config.publish_rate_hz
    sim = BrakingSimulator(config, sample_rate_hz=rate, start_time_s=0.0)
    blocks, t = [], 0.0
    while t < stop_s:
        t = min(t + 1.0 / rate, stop_s)
        blocks.append(sim.advance_to(t))
    sim.trigger_emergency_stop(stop_s, source="topic")
    step = 0.002
    while t < end_s:
        t = min(t + step, end_s)
        blocks.append(sim.advance_to(t))
        step = min(step * 1.7, 0.05)
    tel = Telemetry.concatenate([b for b in blocks if len(b)])
    run = dict(stop_time_s=sim.stop_time_s, stop_source="topic", sample_rate_hz=rate,
               start_time_s=0.0, origin_ns=origin_ns, producer="brake_sim_node")
    with Ros2McapWriter(path, serialize=serialize_message) as w:
        for topic in M.SAMPLE_TOPICS:
            w.add_topic(f"/crane/{topic}", M.TOPICS[topic][1])
        RM.write_parameters(w, config.values, producer="brake_sim_node",
                            extra={"node": "/crane/brake_sim_node", "run": 1})
        stop_ns, stop_written = M.sample_stamp_ns(origin_ns, stop_s), False
        for k, ns, msgs in M.iter_sample_messages(tel, origin_ns):
            if not stop_written and ns >= stop_ns:
                RM.write_run(w, **run)
                stop_written = True
            for topic, msg in msgs.items():
                w.write(f"/crane/{topic}", msg, ns, ns)
        RM.write_run(w, **run, extra={"finished_by": "shutdown"})
    return tel


# the stop at a decimal instant, and at one taken from integer clock nanoseconds as the node
# takes it: t = (received_ns - origin_ns) * 1e-9
@pytest.mark.parametrize("stop", ["decimal", "clock_ns"])
def test_from_reproduces_a_node_like_run_within_numerical_noise(tmp_path, capsys, stop):
    config = load_config(overrides={"rope_length_m": 25.0, "motor_speed_rpm": -712.0})
    origin = 1_765_540_000_123_456_789
    stop_s = 0.3217 if stop == "decimal" else (1_765_540_000_444_321_987 - origin) * 1e-9
    path = tmp_path / f"node_{stop}.mcap"
    tel = _node_like_recording(path, config, stop_s, stop_s + 1.4, origin)
    out = tmp_path / "replay.json"
    rc, stdout, err = cli(capsys, "simulate", "--from", path, "--json", out)
    assert rc == 0, stdout + err
    data = json.loads(out.read_text())["replay"]
    assert data["samples"] == len(tel)
    assert data["rerun_stop_time_s"] == data["recorded_stop_time_s"] == stop_s
    assert data["metadata_layout"] == "crane_brake_sim/1" and data["warnings"] == []
    for row in data["channels"]:
        limit = 1e-9 if row["unit"] == "rad/s" else 1e-6
        assert row["max_abs_diff"] < limit, row


def test_from_detects_a_different_run(recorded, tmp_path, capsys):
    """Samples of one run with the metadata of another (payload 5 % lighter): exit status 1."""
    d, config, model = recorded
    other = config.with_overrides({"payload_mass_kg": config.payload_mass_kg * 0.95})
    fake = SimulationResult(model.telemetry, model.events, model.summary, other)
    path = tmp_path / "fake.mcap"
    export.write_mcap(path, fake, sample_rate_hz=1000.0, start_time_s=-0.05)
    rc, stdout, err = cli(capsys, "simulate", "--from", path)
    assert rc == 1, stdout + err
    assert "NOT reproduced" in stdout and "DIFFERS" in stdout
    rc, stdout, err = cli(capsys, "simulate", "--from", path, "--tolerance-force", "1e9",
                          "--tolerance-moment", "1e9", "--tolerance-torque", "1e9")
    assert rc == 0


# --------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--set", "no_such_key=1"], "no_such_key: unknown parameter"),
    (["simulate", "--set", "payload_mass_kg=-5"], "payload_mass_kg = -5"),
    (["simulate", "--set", "brakes.brake4.failed=maybe"], "brakes.brake4.failed"),
    (["simulate", "--set", "motor_speed_rpm"], "expected key=value"),
    (["simulate", "--duration", "-1"], "simulation.duration_s"),
    (["simulate", "--settle", "-1"], "--settle -1: must be a number of seconds >= 0"),
    (["simulate", "--max-duration", "0"], "--max-duration 0: must be a number of seconds > 0"),
    (["simulate", "no_such_scenario.yaml"], "no_such_scenario.yaml"),
    (["simulate", "--from", "missing.mcap"], "missing.mcap: cannot read"),
    (["report", "missing.mcap"], "missing.mcap: cannot read"),
])
def test_bad_input_one_line_error(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = cli(capsys, *argv)
    assert rc == 2
    line = error_line(err)
    assert needle in line
    assert files_in(tmp_path) == []


def test_foreign_and_broken_files(tmp_path, capsys):
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    foreign = tmp_path / "foreign.mcap"
    with Ros2McapWriter(foreign, serialize=serialize_message) as w:
        w.add_topic("/chatter", "std_msgs/msg/Bool")
        from std_msgs.msg import Bool

        w.write("/chatter", Bool(data=True), 1, 1)
    for path, needle in ((text, "not an MCAP file"), (empty, "not an MCAP file"),
                         (foreign, "not a crane_brake_sim recording")):
        for argv in (["report", path], ["simulate", "--from", path]):
            rc, out, err = cli(capsys, *argv)
            assert rc == 2, (argv, err)
            assert needle in error_line(err)
    assert not (tmp_path / "foreign_plots").exists()
    # crane topics but no run metadata: report works, --from cannot re-run
    bare = tmp_path / "bare.mcap"
    config = load_config(overrides={"simulation.duration_s": 0.3})
    res = simulate(config, sample_rate_hz=500.0)
    with Ros2McapWriter(bare, serialize=serialize_message) as w:
        for topic in M.SAMPLE_TOPICS:
            w.add_topic(f"/crane/{topic}", M.TOPICS[topic][1])
        for k, ns, msgs in M.iter_sample_messages(res.telemetry, 10**18):
            for topic, msg in msgs.items():
                w.write(f"/crane/{topic}", msg, ns, ns)
    rc, out, err = cli(capsys, "report", bare, "--no-plots")
    assert rc == 0 and "no crane_brake_sim run metadata" in err
    rc, out, err = cli(capsys, "simulate", "--from", bare)
    assert rc == 2 and "cannot re-run" in error_line(err)


def test_nothing_half_written(tmp_path, capsys, monkeypatch):
    # an output that cannot be written: fails before anything is written
    rc, out, err = cli(capsys, "simulate", "--duration", "0.3", "--out", tmp_path / "a.mcap",
                       "--json", tmp_path / "nodir" / "s.json")
    assert rc == 2 and "does not exist" in error_line(err)
    assert files_in(tmp_path) == []
    # a failure while writing (after the MCAP file is done): nothing under a final name
    def broken(path, tel):
        Path(path).write_text("time_s,partial\n0.0")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(export, "write_telemetry_csv", broken)
    rc, out, err = cli(capsys, "simulate", "--duration", "0.3", "--out", tmp_path / "a.mcap",
                       "--csv", tmp_path / "csv", "--json", tmp_path / "s.json")
    assert rc == 2 and "No space left on device" in error_line(err)
    assert files_in(tmp_path) == []


def test_subprocess_exit_status_and_help(tmp_path):
    r = cli_subprocess("simulate", "--set", "brakes.brake9.capacity_Nm=100", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("crane-brake-sim: error: brakes.brake9")
    assert len(r.stderr.strip().splitlines()) == 1
    r = cli_subprocess("sweep", "--grid", "motor_speed_rpm=712,abc", cwd=tmp_path)
    assert r.returncode == 2 and "motor_speed_rpm = 'abc'" in r.stderr
    r = cli_subprocess("--help")
    assert r.returncode == 0
    for command in ("simulate", "sweep", "report", "plot"):
        assert command in r.stdout
    r = cli_subprocess("simulate", "--duration", "0.2", "--json", tmp_path / "s.json", "-q")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "s.json").read_text())["simulated_time_s"] == pytest.approx(0.2)


# --------------------------------------------------------------------------- run metadata

def test_run_metadata_round_trip(tmp_path):
    config = load_config(overrides={"payload_mass_kg": 32816.123456789012,
                                    "brakes.brake4.ramp_s": 0.1 + 0.2})
    path = tmp_path / "m.mcap"
    stop = 1.2345678901234567
    with Ros2McapWriter(path) as w:
        RM.write_parameters(w, config.values, config_file="a.yaml", producer="test")
        RM.write_run(w, stop_time_s=None, stop_source="", sample_rate_hz=1000.0,
                     origin_ns=5, producer="test")
        RM.write_run(w, stop_time_s=stop, stop_source="service", sample_rate_hz=1000.0,
                     start_time_s=-0.25, origin_ns=1_765_540_000_123_456_789,
                     producer="test", extra={"stop_detail": "x"})
    meta = RM.read_run_metadata(path)   # the last run record counts
    assert meta.parameters == dict(config.values)
    assert meta.parameters["payload_mass_kg"] == 32816.123456789012
    assert meta.stop_time_s == stop and meta.stop_source == "service"
    assert meta.start_time_s == -0.25 and meta.sample_rate_hz == 1000.0
    assert meta.origin_ns == 1_765_540_000_123_456_789
    assert meta.run_extra == {"stop_detail": "x"}
    assert meta.package_version == RM.package_version() != "unknown"
    assert meta.config().values == config.values
    recs = RM.metadata_records(config.values, stop_time_s=0.5, stop_source="topic",
                               sample_rate_hz=500.0)
    assert RM.read_run_metadata(recs).stop_time_s == 0.5
    with pytest.raises(RM.RunMetadataError):
        RM.read_run_metadata({"something": {"a": "b"}})
    bad = dict(recs)
    bad[RM.PARAMETERS_RECORD] = {**bad[RM.PARAMETERS_RECORD],
                                 "parameters": json.dumps({"payload_mass_kg": -1})}
    with pytest.raises(RM.RunMetadataError, match="payload_mass_kg"):
        RM.read_run_metadata(bad)


# --------------------------------------------------------------------------- the real node

def test_from_reproduces_a_run_recorded_by_the_node(tmp_path, capsys):
    """brake_sim_node in real time (DDS on localhost), stop by service, then --from."""
    sys.path.insert(0, str(REPO_ROOT / "test" / "ros_peers"))
    try:
        from harness import NodeProcess, Peer
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"node test harness not usable: {exc}")
    import signal
    import time

    node = NodeProcess(tmp_path / "node", 79, {"rope_length_m": 30.0,
                                                "motor_speed_rpm": 356.0})
    peer = None
    try:
        peer = Peer(79, name="cli_test_peer")
        try:
            peer.wait_matched(60.0)
        except AssertionError:
            pytest.skip("brake_sim_node did not come up:\n" + node.log()[-2000:])
        time.sleep(0.4)
        response = peer.trigger("trigger_emergency_stop")
        assert response.success, response.message
        time.sleep(1.5)
    finally:
        if peer is not None:
            peer.close()
        node.stop(signal.SIGINT)
    files = node.mcap_files()
    assert len(files) == 1
    # the node's own metadata: the package's layout, nothing else
    meta = RM.read_run_metadata(files[0])
    assert meta.producer == "brake_sim_node" and meta.warnings == []
    assert meta.stop_source == "service" and meta.stop_time_s is not None
    assert meta.run_extra["finished_by"] == "shutdown"
    assert meta.parameters["rope_length_m"] == 30.0 and meta.parameters["motor_speed_rpm"] == 356.0
    assert set(meta.records) == {RM.PARAMETERS_RECORD, RM.RUN_RECORD, export.SUMMARY_RECORD}
    rc, stdout, err = cli(capsys, "simulate", "--from", files[0], "--json", tmp_path / "r.json")
    assert rc == 0, stdout + err
    replay = json.loads((tmp_path / "r.json").read_text())["replay"]
    assert replay["producer"] == "brake_sim_node"
    assert replay["metadata_layout"] == "crane_brake_sim/1"
    assert replay["rerun_stop_time_s"] == replay["recorded_stop_time_s"] == meta.stop_time_s
    rows = replay["channels"]
    from crane_brake_sim.recording.mcap_reader import read_run

    rec = read_run(files[0], with_status=False)
    peaks = {"rope force": np.abs(rec.rope_force_N).max(),
             "girder moment": np.abs(rec.girder_moment_Nm).max()}
    for j, name in enumerate(rec.shaft_names):
        peaks[f"shaft torque {name}"] = np.abs(rec.shaft_torque_Nm[:, j]).max()
    for j, name in enumerate(rec.brake_names):
        peaks[f"brake torque {name}"] = np.abs(rec.brake_torque_Nm[:, j]).max()
    assert set(peaks) == {r["channel"] for r in rows if r["unit"] != "rad/s"}
    assert peaks["girder moment"] > 1e5  # ~1.4e6 N m: an absolute 1e-6 is ~7e-13 of it
    for row in rows:
        if row["unit"] != "rad/s":
            assert row["max_abs_diff"] < 1e-3, row
        # within numerical noise: the node's tick-by-tick and look-ahead steps against one
        # batch run; relative to the channel's peak (rounding scales with the magnitude),
        # never tighter than 1e-6 absolute
        limit = 1e-9 if row["unit"] == "rad/s" else max(1e-6, 1e-12 * peaks[row["channel"]])
        assert row["max_abs_diff"] < limit, (row, limit)
    rc, stdout, err = cli(capsys, "report", files[0], "--no-plots")
    assert rc == 0, err


# --------------------------------------------------------------------------- killed before the stop

def _steady_recording(path: Path, config, end_s: float, origin_ns: int, run_record=None):
    """A node-like file of a run that never stopped: the parameters record and samples from
    t = 0 (stamps origin_ns + round(t * 1e9)); a run record only if ``run_record`` is given
    (kwargs of RM.write_run), as a node killed before the stop left it before the node wrote
    one at the run's start."""
    rate = config.publish_rate_hz
    sim = BrakingSimulator(config, sample_rate_hz=rate, start_time_s=0.0)
    tel = sim.advance_to(end_s)
    with Ros2McapWriter(path, serialize=serialize_message) as w:
        for topic in M.SAMPLE_TOPICS:
            w.add_topic(f"/crane/{topic}", M.TOPICS[topic][1])
        RM.write_parameters(w, config.values, producer="brake_sim_node",
                            extra={"node": "/crane/brake_sim_node", "run": 1})
        if run_record is not None:
            RM.write_run(w, stop_time_s=None, stop_source="", sample_rate_hz=rate,
                         producer="brake_sim_node", **run_record)
        for k, ns, msgs in M.iter_sample_messages(tel, origin_ns):
            for topic, msg in msgs.items():
                w.write(f"/crane/{topic}", msg, ns, ns)
    return tel


def test_a_file_without_clock_origin_reads_from_its_first_stamp(tmp_path, capsys):
    """No run record (the node was killed before its stop): model time 0 at the first
    sample's stamp, not at clock 0; report and --from work on it, quickly."""
    import time

    from crane_brake_sim.recording.mcap_reader import read_run

    config = load_config(overrides={"rope_length_m": 30.0})
    origin = 1_797_000_000_123_456_789
    path = tmp_path / "killed.mcap"
    tel = _steady_recording(path, config, 1.2, origin)
    rec = read_run(path)
    assert rec.origin_ns == origin and rec.metadata.origin_ns == origin
    assert not rec.metadata.origin_known
    assert rec.time_s[0] == 0.0 and rec.time_s[-1] == pytest.approx(1.2, abs=1e-9)
    assert any("first sample's stamp" in w for w in rec.warnings)
    t0 = time.monotonic()
    out = tmp_path / "report.json"
    rc, stdout, err = cli(capsys, "report", path, "--no-plots", "--json", out)
    assert rc == 0, err
    data = json.loads(out.read_text())
    assert data["stop_time_s"] is None
    assert data["simulated_time_s"] == pytest.approx(1.2, abs=1e-9)
    rc, stdout, err = cli(capsys, "simulate", "--from", path, "--json", tmp_path / "r.json")
    assert rc == 0, stdout + err
    replay = json.loads((tmp_path / "r.json").read_text())["replay"]
    assert replay["samples"] == len(tel) and replay["within_tolerance"] is True
    assert replay["recorded_stop_time_s"] is None
    assert time.monotonic() - t0 < 30.0


def test_from_refuses_a_clock_origin_that_does_not_match_the_stamps(tmp_path, capsys):
    """A run record whose origin_ns does not belong to the stamps (0: decades of model time
    before the first sample): report warns, --from exits 2 with one line, quickly."""
    config = load_config(overrides={"rope_length_m": 30.0})
    path = tmp_path / "wrong_origin.mcap"
    _steady_recording(path, config, 0.5, 1_797_000_000_123_456_789,
                      run_record={"origin_ns": 0, "start_time_s": 0.0})
    rc, stdout, err = cli(capsys, "report", path, "--no-plots")
    assert rc == 0, err
    assert "does not match the stamps" in err
    res = cli_subprocess("simulate", "--from", path)
    assert res.returncode == 2, res.stdout + res.stderr
    line = error_line(res.stderr)
    assert "cannot re-run" in line and "origin_ns = 0" in line
    assert "Traceback" not in res.stderr


def test_node_killed_before_the_stop_leaves_a_replayable_file(tmp_path, capsys):
    """brake_sim_node SIGKILLed while running (no stop): its file has the clock origin from
    the run's start; report and --from work on it."""
    sys.path.insert(0, str(REPO_ROOT / "test" / "ros_peers"))
    try:
        from harness import NodeProcess, wait_for
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"node test harness not usable: {exc}")
    import signal
    import time

    from crane_brake_sim.recording.mcap_reader import RecordingError, read_run

    node = NodeProcess(tmp_path / "node", 80, {"rope_length_m": 30.0})

    def samples():
        files = node.mcap_files()
        if not files:
            return 0
        try:  # the file is being written: read what has been flushed so far
            return len(read_run(files[0], with_status=False))
        except RecordingError:
            return 0
    try:
        try:
            wait_for(lambda: samples() >= 1500, 60.0, "1.5 s of samples in the node's file",
                     interval=0.2)
        except AssertionError:
            pytest.skip("brake_sim_node did not record:\n" + node.log()[-2000:])
    finally:
        rc = node.stop(signal.SIGKILL)
    assert rc == -signal.SIGKILL
    files = node.mcap_files()
    assert len(files) == 1
    meta = RM.read_run_metadata(files[0])
    assert meta.warnings == [] and meta.origin_known
    assert meta.stop_time_s is None and meta.sample_rate_hz == 1000.0
    assert meta.start_time_s == 0.0
    rec = read_run(files[0])
    assert rec.truncated and rec.time_s[0] == 0.0 and rec.stamps_ns[0] == meta.origin_ns
    t0 = time.monotonic()
    rc, stdout, err = cli(capsys, "report", files[0], "--no-plots", "--json", tmp_path / "r.json")
    assert rc == 0, err
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["stop_time_s"] is None
    assert data["simulated_time_s"] == pytest.approx(rec.time_s[-1], abs=1e-9)
    assert 1.4 < data["simulated_time_s"] < 60.0
    rc, stdout, err = cli(capsys, "simulate", "--from", files[0])
    assert rc == 0, stdout + err
    assert "reproduced within the tolerance" in stdout
    assert time.monotonic() - t0 < 30.0


def test_summary_text_of_a_run_without_a_stop():
    from crane_brake_sim.cli.common import summary_text
    text = summary_text({"stop_time_s": None, "simulated_time_s": 30.1, "final_phase": "running"})
    assert text.splitlines()[0] == "no emergency stop; 30.1 s simulated; final phase running"
    text = summary_text({"stop_time_s": 0.0, "stop_source": "topic", "simulated_time_s": 2.0,
                         "final_phase": "held"})
    assert text.splitlines()[0].startswith("emergency stop at t = 0 s (topic); 2 s simulated after it")


# --------------------------------------------------------------------------- run length, issue 11

def test_simulate_runs_until_held_by_default(tmp_path, capsys):
    """One brake failed while lowering stops after ~4.1 s: the default run covers it and
    goes on for --settle after held; --duration fixes the length instead."""
    out = tmp_path / "s.json"
    rc, stdout, err = cli(capsys, "simulate", SCENARIOS / "one_brake_failed_lowering.yaml",
                          "--set", "simulation.sample_rate_hz=1000", "--settle", "0.5",
                          "--json", out, "-q")
    assert rc == 0, err
    data = json.loads(out.read_text())
    assert data["final_phase"] == "held" and data["braking_time_s"] > 4.0
    assert data["simulated_time_s"] == pytest.approx(data["braking_time_s"] + 0.5, abs=1.5e-3)
    assert "not held" not in err
    rc, stdout, err = cli(capsys, "simulate", SCENARIOS / "one_brake_failed_lowering.yaml",
                          "--set", "simulation.sample_rate_hz=1000", "--duration", "1.0",
                          "--json", out, "-q")
    data = json.loads(out.read_text())
    assert data["simulated_time_s"] == pytest.approx(1.0, abs=1.5e-3)
    assert data["final_phase"] == "braking" and "not held" in err


def test_simulate_light_payload_strong_brakes_is_not_a_chattering_error(tmp_path, capsys):
    """Issue 11's reproduction: the rope goes slack; the run completes (exit 0)."""
    out = tmp_path / "s.json"
    rc, stdout, err = cli(capsys, "simulate", "--set", "rope_length_m=2", "--set",
                          "motor_speed_rpm=712", "--set", "payload_mass_kg=500", "--set",
                          "brakes.brake4.capacity_Nm=7000", "--set", "brakes.brake6.capacity_Nm=7000",
                          "--set", "brakes.brake4.ramp_s=0.01", "--set", "brakes.brake6.ramp_s=0.01",
                          "--json", out, "-q")
    assert rc == 0, err
    data = json.loads(out.read_text())
    kinds = [e["kind"] for e in data["event_log"]]
    assert "slack" in kinds and "taut" in kinds and data["final_phase"] == "held"
    assert data["min_rope_force_N"] == pytest.approx(0.0, abs=1e-6)  # slack (to round-off)


def test_simulate_json_names_the_motion_and_distances(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc, stdout, err = cli(capsys, "simulate", SCENARIOS / "low_speed_hoisting_025.yaml",
                          "--json", out, "-q")
    assert rc == 0, err
    data = json.loads(out.read_text())
    model = simulate(load_config(SCENARIOS / "low_speed_hoisting_025.yaml"), until_held=True).summary
    for key in ("drum_reversed_before_brakes_act", "backward_motion_before_held",
                "largest_backward_drum_speed_rad_s", "largest_backward_payload_speed_m_s",
                "braking_distance_rope_m", "braking_distance_payload_m", "peak_rope_force_time_s"):
        assert data[key] == model[key], key
    assert data["drum_reversed_before_brakes_act"] is True
    assert "rope paid out on the drum" in stdout and "payload displacement" in stdout
    assert data["shafts"]["ts4"]["peak_time_s"] == model["peak_shaft_torque_time_s"]["ts4"]
