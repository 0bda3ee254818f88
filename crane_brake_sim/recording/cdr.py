"""CDR encoding of the node's topics without rclpy: one encoder for the node and the CLI.

Building a message object and serializing it with ``rclpy.serialization.serialize_message``
costs 20 to 40 us per message; at 1 kHz and five topics that is most of the node's CPU. The
messages of one run have a fixed layout (the joint names, frame ids and array lengths do not
change), so :class:`SampleEncoder` lays each topic's CDR bytes out once (XCDR1, little endian,
the encoding Fast DDS uses for ``sensor_msgs/JointState`` and ``geometry_msgs/WrenchStamped``)
and per sample only packs the stamp and the float64 values into a copy of that template
(about 1.5 us a message).

The result is the CDR that rclpy writes, with two differences that carry no information:
alignment padding is zero (Fast CDR leaves whatever was in its buffer there, so rclpy's bytes
are not even reproducible), and there is no slack after the last field (rclpy's buffer length
counts alignment for empty float64 sequences that is never written). Every reader decodes both
to the same message. :func:`crane_brake_sim.ros.encoder_check.encoder_mismatch` checks that
for a telemetry block: each encoded message deserializes (with rclpy) to exactly the message
:mod:`crane_brake_sim.ros.messages` builds, and agrees byte for byte with rclpy's serialization
outside the padding. The node uses the encoder only if that holds, else it falls back to rclpy.

The module imports no ROS, so ``crane-brake-sim simulate --out`` encodes through it on a
machine without ROS: :class:`SampleEncoder` for the sample topics, :func:`encode_status` for
``status`` and :func:`encode_bool` for the recorded ``emergency_stop``, with the same
zero-padding rule.
"""
from __future__ import annotations

import struct

from crane_brake_sim.recording import node_interface as NI

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_STAMP = struct.Struct("<iI")


class _Layout:
    def __init__(self):
        self.buf = bytearray(_ENCAPSULATION)
        self.pad: set[int] = set()

    def _align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        self.pad.update(range(len(self.buf), len(self.buf) + pad))
        self.buf += b"\x00" * pad

    def octet(self, value: int) -> None:
        self.buf.append(value)

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", value)

    def stamp(self) -> int:
        self._align(4)
        off = len(self.buf)
        self.buf += b"\x00" * 8
        return off

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.u32(len(data))
        self.buf += data

    def f64(self, n: int) -> int:
        self._align(8)
        off = len(self.buf)
        self.buf += b"\x00" * (8 * n)
        return off

    def f64_seq(self, n: int) -> int | None:
        self.u32(n)
        return self.f64(n) if n else None


class _Template:
    """One topic: template bytes, the stamp offset and (offset, Struct) of each value run."""

    def __init__(self, layout: _Layout, stamp_off: int, runs: list[tuple[int | None, int]]):
        self.template = bytes(layout.buf)
        self.pad = frozenset(layout.pad)
        self.stamp_off = stamp_off
        self.runs = [(off, struct.Struct(f"<{n}d")) for off, n in runs if off is not None]

    def encode(self, sec: int, nanosec: int, *value_runs) -> bytes:
        buf = bytearray(self.template)
        _STAMP.pack_into(buf, self.stamp_off, sec, nanosec)
        for (off, st), values in zip(self.runs, value_runs):
            st.pack_into(buf, off, *values)
        return bytes(buf)


def _joint_state(frame: str, names, n_pos: int, n_vel: int, n_eff: int) -> _Template:
    lay = _Layout()
    stamp = lay.stamp()
    lay.string(frame)
    lay.u32(len(names))
    for name in names:
        lay.string(name)
    runs = [(lay.f64_seq(n_pos), n_pos), (lay.f64_seq(n_vel), n_vel), (lay.f64_seq(n_eff), n_eff)]
    return _Template(lay, stamp, runs)


def _wrench(frame: str) -> _Template:
    lay = _Layout()
    stamp = lay.stamp()
    lay.string(frame)
    off = lay.f64(6)  # force x y z, torque x y z
    return _Template(lay, stamp, [(off, 6)])


class SampleEncoder:
    """CDR bytes of the five sample topics for telemetry blocks with these names."""

    def __init__(self, shaft_names, brake_names, body_names):
        S, B, R = len(shaft_names), len(brake_names), len(body_names)
        self.names = (tuple(shaft_names), tuple(brake_names), tuple(body_names))
        self._shaft = _joint_state(NI.FRAME_DRIVETRAIN, shaft_names, 0, 0, S)
        self._brake = _joint_state(NI.FRAME_DRIVETRAIN, brake_names, B, B, B)
        self._joints = _joint_state(NI.FRAME_DRIVETRAIN, [*body_names, NI.HOOK_JOINT],
                                    R + 1, R + 1, 0)
        self._rope = _wrench(NI.FRAME_HOOK)
        self._girder = _wrench(NI.FRAME_GIRDER)
        # {topic: byte offsets of alignment padding}: zero here, whatever rclpy leaves there
        self.pad = dict(zip(NI.SAMPLE_TOPICS, (t.pad for t in (
            self._shaft, self._brake, self._rope, self._joints, self._girder))))

    def encode_block(self, tel, origin_ns: int, k0: int = 0, k1: int | None = None):
        """``[(stamp_ns, [bytes per topic in SAMPLE_TOPICS order]), ...]`` of samples k0..k1-1."""
        k1 = len(tel) if k1 is None else k1
        sl = slice(k0, k1)
        times = tel.time_s[sl].tolist()
        shaft = tel.shaft_torque_Nm[sl].tolist()
        b_pos = tel.brake_angle_rad[sl].tolist()
        b_vel = tel.brake_speed_rad_s[sl].tolist()
        b_eff = tel.brake_torque_Nm[sl].tolist()
        rope = tel.rope_force_N[sl].tolist()
        j_pos = tel.body_angle_rad[sl].tolist()
        j_vel = tel.body_speed_rad_s[sl].tolist()
        hook_p = tel.hook_position_m[sl].tolist()
        hook_v = tel.hook_velocity_m_s[sl].tolist()
        girder = tel.girder_moment_Nm[sl].tolist()
        out = []
        enc_s, enc_b, enc_j = self._shaft.encode, self._brake.encode, self._joints.encode
        enc_r, enc_g = self._rope.encode, self._girder.encode
        stamp_ns, split = NI.sample_stamp_ns, NI.split_stamp
        for i, t in enumerate(times):
            ns = stamp_ns(origin_ns, t)
            sec, nsec = split(ns)
            out.append((ns, [
                enc_s(sec, nsec, shaft[i]),
                enc_b(sec, nsec, b_pos[i], b_vel[i], b_eff[i]),
                enc_r(sec, nsec, (0.0, 0.0, rope[i], 0.0, 0.0, 0.0)),
                enc_j(sec, nsec, j_pos[i] + [hook_p[i]], j_vel[i] + [hook_v[i]]),
                enc_g(sec, nsec, (0.0, 0.0, 0.0, girder[i], 0.0, 0.0)),
            ]))
        return out


class SensorEncoder:
    """CDR bytes of the four sensor topics (``NI.SENSOR_TOPICS``) for
    :class:`~crane_brake_sim.sensors.Measurements` blocks."""

    def __init__(self):
        self._motor = _joint_state(NI.FRAME_DRIVETRAIN, [NI.MOTOR_ENCODER_JOINT], 1, 1, 0)
        self._drum = _joint_state(NI.FRAME_DRIVETRAIN, [NI.DRUM_ENCODER_JOINT], 1, 1, 0)
        self._load = _wrench(NI.FRAME_LOAD_CELL)
        self._hook = _joint_state(NI.FRAME_HOOK, [NI.HOOK_JOINT], 1, 0, 0)
        self.pad = dict(zip(NI.SENSOR_TOPICS, (t.pad for t in (
            self._motor, self._drum, self._load, self._hook))))

    def encode_block(self, m, origin_ns: int):
        """``[(stamp_ns, [bytes per topic in SENSOR_TOPICS order]), ...]`` of the block; None
        for a sensor in dropout (NaN reading: nothing is published or recorded)."""
        cols = (m.time_s.tolist(), m.motor_angle_rad.tolist(), m.motor_speed_rad_s.tolist(),
                m.drum_angle_rad.tolist(), m.drum_speed_rad_s.tolist(), m.load_cell_N.tolist(),
                m.hook_position_m.tolist())
        stamp_ns, split = NI.sample_stamp_ns, NI.split_stamp
        out = []
        for t, ma, ms, da, ds, f, h in zip(*cols):
            ns = stamp_ns(origin_ns, t)
            sec, nsec = split(ns)
            datas = [self._motor.encode(sec, nsec, (ma,), (ms,)),
                     self._drum.encode(sec, nsec, (da,), (ds,)),
                     self._load.encode(sec, nsec, (0.0, 0.0, f, 0.0, 0.0, 0.0)),
                     self._hook.encode(sec, nsec, (h,))]
            if ma != ma or da != da or f != f or h != h:   # NaN: a sensor in dropout
                datas = [None if v != v else d for d, v in zip(datas, (ma, da, f, h))]
            out.append((ns, datas))
        return out


def encode_status(stamp_ns: int, entries) -> bytes:
    """CDR of a ``diagnostic_msgs/DiagnosticArray`` stamped ``stamp_ns`` (empty frame id) whose
    statuses are ``entries`` (:class:`~crane_brake_sim.recording.node_interface.StatusEntry`)."""
    lay = _Layout()
    _STAMP.pack_into(lay.buf, lay.stamp(), *NI.split_stamp(stamp_ns))
    lay.string("")
    lay.u32(len(entries))
    for entry in entries:
        lay.octet(entry.level)
        lay.string(entry.name)
        lay.string(entry.message)
        lay.string(entry.hardware_id)
        lay.u32(len(entry.values))
        for key, value in entry.values:
            lay.string(key)
            lay.string(value)
    return bytes(lay.buf)


def encode_string(text: str) -> bytes:
    """CDR of a ``std_msgs/String``: length with the NUL, the UTF-8 bytes, the NUL."""
    data = text.encode("utf-8") + b"\x00"
    return _ENCAPSULATION + struct.pack("<I", len(data)) + data


def encode_bool(value: bool) -> bytes:
    """CDR of a ``std_msgs/Bool`` (no slack after the field, as the other encoders)."""
    return _ENCAPSULATION + (b"\x01" if value else b"\x00")
