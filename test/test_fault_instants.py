"""Fault instants on the sample grid in integer nanoseconds (issue 22 item 7).

A sensor fault ``at_s: 0.1`` after a stop at 0.31 s is due at 0.31 + 0.1 =
0.41000000000000003 s in floating point: compared as floats it missed the 0.410 s sample (the
step to 0.41 s did not hand it out, the sample went out unfaulted, and the fault acted from the
next one). Compared on the grid in nanoseconds it acts on the 0.410 s sample.
"""
import numpy as np

from crane_brake_sim.model.actions import SensorFault
from crane_brake_sim.model.faults import FaultSchedule, grid_ns
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.sensors.faults import SensorFaults

SCENARIO = """\
faults:
  - at_s: 0.1
    sensor: drum_encoder
    mode: dropout
"""


def test_a_fault_after_the_stop_is_due_at_the_sample_of_its_instant(tmp_path):
    (tmp_path / "s.yaml").write_text(SCENARIO)
    schedule = FaultSchedule(load_config(tmp_path / "s.yaml"), start_time_s=0.0)
    assert 0.31 + 0.1 > 0.41                      # the round-off this is about
    assert schedule.due(0.40, 0.31) == []
    due = schedule.due(0.41, 0.31)
    assert [grid_ns(t) for t, _ in due] == [410_000_000]
    assert due[0][1] == SensorFault("drum_encoder", "dropout")


def test_a_sensor_fault_acts_on_the_sample_at_its_instant_despite_round_off():
    faults = SensorFaults()
    faults.apply(SensorFault("load_cell", "dropout"), 0.31 + 0.1)
    times = np.round(np.arange(0.39, 0.4301, 0.01), 2)   # 0.39 0.40 0.41 0.42 0.43
    out, = faults.filter("load_cell", times, [np.arange(5.0)])
    assert np.isfinite(out[:2]).all() and np.isnan(out[2:]).all()
    # an instant just before a sample (by round-off, not by a nanosecond) is that sample's
    faults = SensorFaults()
    faults.apply(SensorFault("load_cell", "dropout"), 0.41 - 1e-15)
    out, = faults.filter("load_cell", times, [np.arange(5.0)])
    assert np.isfinite(out[:2]).all() and np.isnan(out[2:]).all()
