"""Your own rclpy node beside the test bench: :meth:`CraneSim.attach` and what it keeps.

Two things make a controller test lose samples or commands without a word: the crane node
publishes a sample before its writer has matched the controller's reader (a volatile sample
is then not delivered), or the controller publishes a command before its writer has matched
the node's reader (``wait_for_all_acked`` returns True at once: there is no reader to wait
for). :class:`AttachedNode` takes a node's subscriptions and publishers on the crane's topics
and

* waits until they are matched on both sides: this side sees the node's endpoints, and the
  node's side (its ``endpoints`` service) sees at least as many readers and writers as this
  process has on each topic;
* counts what each subscription's callback has *taken* (the callback is wrapped: the stamp of
  each message is noted after the controller's callback returned), so a step can wait until
  the controller has seen the step's samples;
* counts what each publisher has sent, so the next step waits until the node's reader has
  acknowledged it (and the node's step reply confirms that it had it).
"""
from __future__ import annotations

import functools
from typing import Any

from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.harness import header_stamp_ns


def message_stamp_ns(msg: Any) -> int:
    """The header stamp of a message (CDR bytes of a stamped message or a message object);
    -1 for a message without a header."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return header_stamp_ns(bytes(msg)) if len(msg) >= 12 else -1
    header = getattr(msg, "header", None)
    if header is None:
        return -1
    return M.stamp_ns(header.stamp)


class AttachedNode:
    """One attached node's endpoints on the crane's topics (see the module docstring)."""

    def __init__(self, node, namespace: str, cond, *, node_publishes=None,
                 node_subscribes=None):
        """``node_publishes`` / ``node_subscribes``: the crane node's topics (full names; None:
        every topic under ``namespace``); only endpoints on them are taken (a controller's own
        topics, /rosout and the parameter events are not the crane's)."""
        self.node = node
        self.ns = namespace.rstrip("/")
        self._cond = cond                     # the client's condition (notified on a take)
        self.subscriptions: dict[str, Any] = {}   # full topic -> Subscription
        self.publishers: dict[str, Any] = {}
        self.seen: dict[str, int] = {}        # full topic -> stamp of the last message taken
        self.taken: dict[str, int] = {}       # full topic -> messages taken
        self.sent: dict[str, int] = {}        # full topic -> messages published
        self.unacked: set = set()             # publishers with a message not yet acked
        self._originals: list[tuple[Any, str, Any]] = []
        for sub in list(node.subscriptions):
            if self._ours(sub.topic_name, node_publishes):
                self._wrap_subscription(sub)
        for pub in list(node.publishers):
            if self._ours(pub.topic_name, node_subscribes):
                self._wrap_publisher(pub)

    def _ours(self, topic: str, crane_topics) -> bool:
        if crane_topics is not None:
            return topic in crane_topics
        return topic.startswith(self.ns + "/") and not topic.endswith("/rosout")

    def relative(self, topic: str) -> str:
        return topic[len(self.ns) + 1:]

    # ------------------------------------------------------------------ wrapping
    def _wrap_subscription(self, sub) -> None:
        topic = sub.topic_name
        original = sub.callback
        cond = self._cond
        self.subscriptions[topic] = sub
        self.seen[topic] = -1
        self.taken[topic] = 0

        @functools.wraps(original)   # (same signature: rclpy looks at it for message info)
        def taken(*args):
            result = original(*args)
            stamp = message_stamp_ns(args[0]) if args else -1
            with cond:
                self.seen[topic] = max(self.seen[topic], stamp)
                self.taken[topic] += 1
                cond.notify_all()
            return result

        sub.callback = taken
        self._originals.append((sub, "callback", original))

    def _wrap_publisher(self, pub) -> None:
        topic = pub.topic_name
        original = pub.publish
        self.publishers[topic] = pub
        self.sent[topic] = 0

        def publish(msg):
            original(msg)
            with self._cond:
                self.sent[topic] += 1
                self.unacked.add(pub)

        pub.publish = publish
        self._originals.append((pub, "publish", None))

    def detach(self) -> None:
        """Put the callbacks and publish methods back."""
        for obj, attr, original in self._originals:
            if attr == "callback":
                obj.callback = original
            else:
                try:
                    del obj.publish   # the instance attribute: the class's method again
                except AttributeError:
                    pass
        self._originals.clear()

    # ------------------------------------------------------------------ matching
    def unmatched_here(self) -> list[str]:
        """Topics whose endpoints do not see the node's side yet (from this process)."""
        out = [f"subscription {t} (no publisher)" for t, s in self.subscriptions.items()
               if s.get_publisher_count() < 1]
        out += [f"publisher {t} (no subscription)" for t, p in self.publishers.items()
                if p.get_subscription_count() < 1]
        return out

    def reset_seen(self) -> None:
        """After a reset: stamps count from 0 again."""
        for topic in self.seen:
            self.seen[topic] = -1
