"""Does the fast CDR encoder (recording/cdr.py) write the messages rclpy would send?

The node asks once per configuration's names before it publishes with the encoder (else it
serializes with rclpy); the tests ask the same of their telemetry. Here, not in recording/,
because the answer needs rclpy and the node's message builders (:mod:`.messages`).
"""
from __future__ import annotations

from rclpy.serialization import deserialize_message, serialize_message

from crane_brake_sim.ros import messages as M


def encoder_mismatch(encoder, tel, origin_ns: int = 1_700_000_000_000_000_000) -> str:
    """'' if every sample of ``tel`` encodes (:class:`~crane_brake_sim.recording.cdr.
    SampleEncoder` ``encoder``) to the message rclpy would send, else why not."""
    for k, (ns, datas) in enumerate(encoder.encode_block(tel, origin_ns)):
        msgs = M.sample_messages(tel, k, ns)
        for topic, data in zip(M.SAMPLE_TOPICS, datas):
            msg = msgs[topic]
            if deserialize_message(data, type(msg)) != msg:
                return f"{topic}: sample {k} does not decode to the message"
            ref = serialize_message(msg)
            if len(ref) < len(data) or not same_outside_padding(ref, data, encoder.pad[topic]):
                return f"{topic}: sample {k} differs from rclpy's CDR"
    return ""


def same_outside_padding(ref: bytes, data: bytes, pad: set) -> bool:
    """``data`` equals ``ref`` at every byte offset that is not alignment padding."""
    return all(ref[i] == b or i in pad for i, b in enumerate(data))
