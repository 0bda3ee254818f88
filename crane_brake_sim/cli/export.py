"""Writing a batch run: MCAP with the node's topics, and CSV.

The MCAP file has the topics, types, frame ids and QoS metadata of ``brake_sim_node``
(:mod:`crane_brake_sim.recording.node_interface`, the definitions the node's messages are built
from), and its messages are encoded by :mod:`crane_brake_sim.recording.cdr`, the node's own
encoder: the same sample gives the same bytes from the node and from the CLI, and writing MCAP
needs no ROS installation. Plus the run metadata of
:mod:`crane_brake_sim.recording.run_metadata` and the summary (``braking_summary``, the node's
key names).
"""
from __future__ import annotations

import csv
import json
import os
import time
from typing import Any, Iterable, Mapping

import numpy as np

from crane_brake_sim.model.summary_rows import csv_value, flatten_summary

PRODUCER = "crane-brake-sim simulate"
SUMMARY_RECORD = "braking_summary"   # same name as the node's


def flat_summary_strings(summary: Mapping[str, Any]) -> dict[str, str]:
    """The node's ``braking_summary`` layout (nested dicts -> ``key.sub``), full precision:
    the scalars of :func:`~crane_brake_sim.model.summary_rows.flatten_summary` as :func:`csv_value`
    writes them."""

    return {key: csv_value(value) for key, value in flatten_summary(summary).items()}


def status_indices(tel, sample_rate_hz: float, status_rate_hz: float) -> list[int]:
    """Samples at which a status message goes out: every 1/status_rate_hz and at each phase
    change (as the node does), and the last sample."""
    n = len(tel)
    if not n:
        return []
    step = max(1, int(round(sample_rate_hz / status_rate_hz)))
    idx = set(range(0, n, step))
    changes = np.nonzero(np.diff(tel.phase.astype(np.int16)))[0] + 1
    idx.update(int(k) for k in changes)
    idx.add(n - 1)
    return sorted(idx)


def fixed_origin_ns(start_time_s: float) -> int:
    """The clock origin that stamps the run's start (model time ``start_time_s``) at 0:
    simulated time from 0, as the node's sim and lockstep modes stamp a run."""
    return -int(round(float(start_time_s) * 1e9))


def wall_clock_origin_ns() -> int:
    """The system clock now, in whole milliseconds (``--wall-clock-stamps``)."""
    return time.time_ns() // 1_000_000 * 1_000_000


def write_mcap(path: str | os.PathLike, result, *, sample_rate_hz: float, start_time_s: float,
               origin_ns: int | None = None, config_file: str = "",
               namespace: str | None = None, extra_run: Mapping[str, Any] | None = None,
               summary: Mapping[str, Any] | None = None, stop_source: str | None = None,
               progress=None) -> dict[str, Any]:
    """Write ``result`` (a SimulationResult) as the node would have recorded it.

    Sample stamps: ``origin_ns + round(t * 1e9)`` (t: model time; the node's rule);
    ``origin_ns`` defaults to :func:`fixed_origin_ns` (the run's start at stamp 0: identical
    runs give identical files; :func:`wall_clock_origin_ns` for real times); ``namespace`` to
    the node's. Returns a few facts about the file.
    """
    from crane_brake_sim.model.summary import SummaryAccumulator
    from crane_brake_sim.recording import node_interface as NI
    from crane_brake_sim.recording import run_metadata as RM
    from crane_brake_sim.recording.cdr import (SampleEncoder, SensorEncoder, encode_bool,
                                               encode_status, encode_string)
    from crane_brake_sim.sensors import SensorSet
    from crane_brake_sim.recording.mcap_ros2 import Ros2McapWriter

    tel, events, config = result.telemetry, result.events, result.config
    if origin_ns is None:
        origin_ns = fixed_origin_ns(start_time_s)
    qos = NI.qos_values()
    if namespace is None:
        namespace = NI.DEFAULT_NAMESPACE
    names = {topic: NI.topic_name(topic, namespace) for topic in qos}
    stop_time = tel.stop_time_s
    stop_event = next((e for e in events if e.kind in ("stop", "limit_switch")), None)
    if stop_event is not None and stop_event.kind == "limit_switch":
        stop_source = "limit_switch"
    else:
        stop_source = stop_source or "batch"
    writer = Ros2McapWriter(path)
    try:
        for topic in (*NI.TELEMETRY_TOPICS, NI.STATUS_TOPIC):
            writer.add_topic(names[topic], NI.TOPIC_TYPES[topic], qos[topic])
        writer.add_topic(names[NI.EMERGENCY_STOP_TOPIC], NI.EMERGENCY_STOP_TYPE,
                         qos[NI.EMERGENCY_STOP_TOPIC])
        writer.add_topic(names[NI.APPLIED_ACTIONS_TOPIC], NI.APPLIED_ACTIONS_TYPE,
                         qos[NI.APPLIED_ACTIONS_TOPIC])
        # the actions that acted on the run (the scenario's faults:), as the node records them
        actions = list(getattr(result, "actions", None) or [])
        for record in actions:
            ns = NI.sample_stamp_ns(origin_ns, float(record["t_s"]))
            writer.write(names[NI.APPLIED_ACTIONS_TOPIC],
                         encode_string(json.dumps(record, sort_keys=True)), ns, ns)
        RM.write_parameters(writer, config.values, config_file=config_file, producer=PRODUCER)
        # simulated time after the stop as run (a run until held is not the configured one)
        duration = (float(tel.time_s[-1]) - stop_time if stop_time is not None and len(tel)
                    else float(config.simulation.duration_s))
        run_extra = {"stop_detail": stop_event.detail if stop_event else "",
                     "duration_s": repr(duration)}
        run_extra.update(extra_run or {})
        RM.write_run(writer, stop_time_s=stop_time, stop_source=stop_source,
                     sample_rate_hz=sample_rate_hz, start_time_s=start_time_s,
                     origin_ns=origin_ns, producer=PRODUCER, extra=run_extra)

        status_at = set(status_indices(tel, sample_rate_hz, config.status_rate_hz))
        acc = SummaryAccumulator(config)
        ev_times = np.array([e.time_s for e in events]) if events else np.empty(0)
        fed_k = 0
        fed_e = 0
        stop_written = stop_source == "limit_switch" or stop_time is None
        n = len(tel)
        report_every = max(1, n // 20)
        stop_ns = NI.sample_stamp_ns(origin_ns, stop_time) if stop_time is not None else None
        encoder = SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)
        sample_channels = [names[topic] for topic in NI.TELEMETRY_TOPICS]
        sensors, sensor_encoder = SensorSet(config, sample_rate_hz), SensorEncoder()
        for t_s, fault in result.sensor_faults:
            sensors.apply(fault, float(t_s))
        block = 1024  # samples encoded at a time: bounded memory for long runs
        for k0 in range(0, n, block):
            k1 = min(n, k0 + block)
            sensed = sensor_encoder.encode_block(sensors.measure(tel, k0, k1), origin_ns)
            for k, (ns, datas), (_, sensor_datas) in zip(
                    range(k0, k1), encoder.encode_block(tel, origin_ns, k0, k1), sensed):
                datas = datas + sensor_datas
                if not stop_written and ns >= stop_ns:
                    writer.write(names[NI.EMERGENCY_STOP_TOPIC], encode_bool(True), stop_ns,
                                 stop_ns)
                    stop_written = True
                for channel, data in zip(sample_channels, datas):
                    if data is not None:  # None: a sensor in dropout
                        writer.write(channel, data, ns, ns)
                if k in status_at:
                    t_k = float(tel.time_s[k])
                    e_to = int(np.searchsorted(ev_times, t_k + 1e-9, side="right"))
                    acc.update(tel.take(slice(fed_k, k + 1)), events[fed_e:e_to])
                    fed_k, fed_e = k + 1, e_to
                    entries = NI.status_entries(tel, k, summary=acc.as_dict())
                    writer.write(names[NI.STATUS_TOPIC], encode_status(ns, entries), ns, ns)
                if progress is not None and (k % report_every == 0 or k == n - 1):
                    progress(k + 1, n)
        writer.add_metadata(SUMMARY_RECORD, flat_summary_strings(summary or result.summary))
        count = writer.message_count
    finally:
        writer.close()
    return {"messages": count, "origin_ns": origin_ns, "stop_source": stop_source,
            "topics": sorted(names.values())}


# --------------------------------------------------------------------------- CSV

def telemetry_columns(tel) -> list[tuple[str, np.ndarray]]:
    """(column name, 1-D array) of every Telemetry field; per-item fields as ``field.item``."""
    cols: list[tuple[str, np.ndarray]] = []
    per = {"shaft_torque_Nm": tel.shaft_names, "brake_torque_Nm": tel.brake_names,
           "brake_capacity_Nm": tel.brake_names, "brake_angle_rad": tel.brake_names,
           "brake_speed_rad_s": tel.brake_names, "brake_state": tel.brake_names,
           "friction_power_W": tel.brake_names, "friction_work_J": tel.brake_names,
           "body_angle_rad": tel.body_names, "body_speed_rad_s": tel.body_names}
    for name in tel.array_fields():
        values = getattr(tel, name)
        if values.ndim == 1:
            cols.append((name, values))
        else:
            for j, item in enumerate(per.get(name, [str(i) for i in range(values.shape[1])])):
                cols.append((f"{name}.{item}", values[:, j]))
    return cols


def write_telemetry_csv(path: str | os.PathLike, tel) -> None:
    cols = telemetry_columns(tel)
    header = ",".join(c for c, _ in cols)
    fmts = ["%d" if np.issubdtype(a.dtype, np.integer) else "%.17g" for _, a in cols]
    data = np.column_stack([a.astype(np.float64) if not np.issubdtype(a.dtype, np.integer)
                            else a for _, a in cols]) if len(tel) else np.empty((0, len(cols)))
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(header + "\n")
        if len(tel):
            np.savetxt(f, data, fmt=fmts, delimiter=",")


def write_events_csv(path: str | os.PathLike, events: Iterable) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "kind", "subject", "detail"])
        for e in events:
            w.writerow([repr(float(e.time_s)), e.kind, e.subject, e.detail])


def write_summary_csv(path: str | os.PathLike, flat: Mapping[str, Any]) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(["key", "value"])
        for key, value in flat.items():
            w.writerow([key, csv_value(value)])


