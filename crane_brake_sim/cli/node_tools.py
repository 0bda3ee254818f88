"""``crane-brake-sim watch | stop | reset``: a running brake_sim_node from the terminal, for
installs without the ros2 CLI (the PyPI venv of tools/install.sh has rclpy but no ``ros2``).

* ``watch``  a live table of the latest telemetry and the status, refreshed every
  ``--interval`` s (``--count N`` / ``--once``: that many screens, then exit)
* ``stop``   the emergency stop: the ``trigger_emergency_stop`` service (the node's reply is
  printed), or with ``--topic`` a ``std_msgs/Bool`` true on ``emergency_stop``
* ``reset``  the ``reset`` service: finish the MCAP file, start a new run

Each takes ``--namespace`` (default /crane) and ``--timeout`` (how long to wait for the node,
default 10 s: DDS discovery takes one to three). Exit status: 0 done; 4 no node answered in
the namespace within the timeout; 5 the node answered but refused (its reply says why); 6 more
than one node answers in the namespace (``--all`` acts on all of them).
The ROS domain is the environment's (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``).
"""
from __future__ import annotations

import re
import sys
import time

from .common import EXIT_OK, CliError, info

EXIT_NO_NODE = 4
EXIT_REFUSED = 5
EXIT_SEVERAL = 6        # more than one node answers in the namespace (and no --all)
DEFAULT_NAMESPACE = "/crane"
DEFAULT_TIMEOUT_S = 10.0
TELEMETRY_TOPICS = ("rope_force", "girder_moment", "shaft_torques", "brake_torques",
                    "joint_states")
CLEAR_SCREEN = "\x1b[H\x1b[2J"


def _common_arguments(p) -> None:
    p.add_argument("--namespace", "-n", default=DEFAULT_NAMESPACE,
                   help=f"the node's namespace (default {DEFAULT_NAMESPACE})")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="SECONDS",
                   help=f"how long to wait for the node (default {DEFAULT_TIMEOUT_S:g} s)")
    p.add_argument("--all", action="store_true",
                   help="act although more than one node answers in the namespace (without "
                        f"it that is refused, exit status {EXIT_SEVERAL})")


def add_parsers(sub) -> None:
    p = sub.add_parser("watch", help="live table of a running node's telemetry and status",
                       description="Subscribe to a running brake_sim_node and show the latest "
                                   "telemetry and status, refreshed in place (Ctrl-C quits).")
    _common_arguments(p)
    p.add_argument("--interval", type=float, default=0.5, metavar="SECONDS",
                   help="refresh period (default 0.5 s)")
    p.add_argument("--count", type=int, default=0, metavar="N",
                   help="show N screens, then exit (default: until Ctrl-C)")
    p.add_argument("--once", action="store_true", help="one screen, then exit (--count 1)")
    p.set_defaults(func=run_watch)

    p = sub.add_parser("stop", help="send the emergency stop to a running node",
                       description="Trigger the emergency stop of a running brake_sim_node "
                                   "(service trigger_emergency_stop; --topic: the "
                                   "emergency_stop topic) and print its reply.")
    _common_arguments(p)
    p.add_argument("--topic", action="store_true",
                   help="publish std_msgs/Bool true on emergency_stop instead of calling the "
                        "service (what a safety controller does; no reply)")
    p.set_defaults(func=run_stop)

    p = sub.add_parser("reset", help="reset a running node (new run from steady motion)",
                       description="Call the reset service of a running brake_sim_node: it "
                                   "finishes the MCAP file and starts a new run.")
    _common_arguments(p)
    p.set_defaults(func=run_reset)


def _check(args) -> None:
    if args.timeout <= 0:
        raise CliError(f"--timeout {args.timeout:g}: must be > 0 seconds")
    problem = namespace_problem(args.namespace)
    if problem:  # (rclpy would end in InvalidTopicNameException, exit 1)
        raise CliError(f"--namespace {args.namespace!r}: not a valid ROS namespace ({problem}); "
                       "allowed: '/' or names separated by single '/', each of letters, digits "
                       "and '_', not starting with a digit, e.g. /crane or /plant/crane_1")


_NAMESPACE_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def namespace_problem(namespace: str) -> str:
    """What is wrong with ``namespace`` by the ROS 2 rules (rmw_validate_namespace), "" if
    nothing; a leading '/' may be left out (the commands make the name absolute)."""
    if not namespace:
        return "empty"
    if namespace == "/":
        return ""
    if namespace.startswith("~"):
        return "'~' (the node's private namespace) is not a namespace"
    body = namespace[1:] if namespace.startswith("/") else namespace
    if body.endswith("/"):
        return "ends with '/'"
    for token in body.split("/"):
        if token == "":
            return "'//' (an empty name)"
        if not _NAMESPACE_TOKEN.match(token):
            bad = next((c for c in token if not (c.isascii() and (c.isalnum() or c == "_"))),
                       None)
            return (f"{token!r} has the character {bad!r}" if bad is not None
                    else f"{token!r} starts with a digit")
    return ""


def _no_node(args, what: str) -> CliError:
    return CliError(f"no brake_sim_node found in {args.namespace} within {args.timeout:g} s "
                    f"({what}); is it running, with this namespace (--namespace) and "
                    "ROS_DOMAIN_ID?", EXIT_NO_NODE)


def _session():
    try:
        from .ros_session import RosSession
        return RosSession()
    except ImportError as exc:
        raise CliError(f"this command needs rclpy (ROS 2 Jazzy): {exc}") from None


# --------------------------------------------------------------------------- how many nodes

def _nodes_answering(session, args) -> int:
    """How many nodes serve the namespace: the publishers of its status topic that this
    participant has discovered, or what a node itself counts (``nodes_in_namespace`` on its
    status: it has been watching since it started), whichever is more. Waits for the first
    (0 if none within --timeout), then a short while for the discovery of others."""
    from diagnostic_msgs.msg import DiagnosticArray

    from .ros_session import STATUS_TOPIC, full_name

    topic = full_name(args.namespace, STATUS_TOPIC)
    reported: list[int] = []

    def on_status(msg) -> None:
        for st in msg.status:
            for kv in st.values:
                if kv.key == "nodes_in_namespace":
                    try:
                        reported.append(int(kv.value))
                    except ValueError:
                        pass
        reported.append(1)

    session.subscribe(DiagnosticArray, topic, on_status)
    deadline = time.monotonic() + args.timeout
    graph = session.node.count_publishers(topic)
    while graph == 0 and not reported:
        if time.monotonic() > deadline:
            return 0          # the caller's own wait says that no node answered
        time.sleep(0.02)
        graph = session.node.count_publishers(topic)
    # others may be discovered a moment after the first (a tenth of --timeout, 0.5 to 2 s)
    settle = time.monotonic() + min(2.0, max(0.5, 0.1 * args.timeout))
    while time.monotonic() < settle and max(graph, *reported, 0) < 2:
        time.sleep(0.05)
        graph = session.node.count_publishers(topic)
    return max(graph, *reported, 0)


def _check_single(session, args, verb: str) -> int:
    n = _nodes_answering(session, args)
    if n > 1 and not args.all:
        raise CliError(f"{n} nodes answer in {args.namespace} (two brake_sim_node in one "
                       f"namespace on this ROS domain): refusing to {verb} more than one; give "
                       f"--all to {verb} all {n}, or give each node its own namespace",
                       EXIT_SEVERAL)
    if n > 1:
        info(f"{n} nodes answer in {args.namespace}: --all, so all of them")
    return n


# --------------------------------------------------------------------------- stop / reset

def _call(args, relative: str, done_verb: str) -> int:
    from .ros_session import full_name

    _check(args)
    service = full_name(args.namespace, relative)
    with _session() as session:
        _check_single(session, args, "stop" if "stop" in relative else "reset")
        ok, message = _call_in(session, args, relative)
    if not ok:
        raise CliError(f"{service}: the node refused: {message}", EXIT_REFUSED)
    print(f"{done_verb}: {message}" if message else done_verb)
    return EXIT_OK


def run_stop(args) -> int:
    from .ros_session import EMERGENCY_STOP_TOPIC, TRIGGER_EMERGENCY_STOP_SERVICE, full_name

    if not args.topic and not args.all:
        return _call(args, TRIGGER_EMERGENCY_STOP_SERVICE, "emergency stop sent")
    _check(args)
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    topic = full_name(args.namespace, EMERGENCY_STOP_TOPIC)
    with _session() as session:
        n = _check_single(session, args, "stop")
        if n <= 1 and not args.topic:   # --all, and one node after all: its service
            ok, message = _call_in(session, args, TRIGGER_EMERGENCY_STOP_SERVICE)
            if not ok:
                raise CliError(f"the node refused the stop: {message}", EXIT_REFUSED)
            print(f"emergency stop sent: {message}" if message else "emergency stop sent")
            return EXIT_OK
        # the topic reaches every matched subscriber (a service call reaches the servers its
        # request writer has matched so far, which need not be all of them): wait until all
        # n nodes' subscriptions are matched, then publish and wait for every acknowledgement
        pub = session.node.create_publisher(
            Bool, topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() < max(n, 1):
            if time.monotonic() > deadline:
                if pub.get_subscription_count() == 0:
                    raise _no_node(args, f"nothing subscribes to {topic}")
                raise CliError(f"{topic}: {pub.get_subscription_count()} of the {n} nodes "
                               f"subscribe within {args.timeout:g} s; nothing published",
                               EXIT_NO_NODE)
            time.sleep(0.02)
        pub.publish(Bool(data=True))
        if not pub.wait_for_all_acked(_duration(args.timeout)):
            raise CliError(f"{topic}: the stop was not acknowledged within {args.timeout:g} s",
                           EXIT_NO_NODE)
    print(f"emergency stop published on {topic}" + (f" to {n} nodes" if n > 1 else ""))
    return EXIT_OK


def _call_in(session, args, relative: str) -> tuple[bool, str]:
    from .ros_session import NoNodeError, full_name

    try:
        return session.call_trigger(full_name(args.namespace, relative), args.timeout)
    except NoNodeError as exc:
        raise _no_node(args, str(exc)) from None


def _duration(seconds: float):
    from rclpy.duration import Duration

    return Duration(nanoseconds=int(seconds * 1e9))


def run_reset(args) -> int:
    from .ros_session import RESET_SERVICE

    return _call(args, RESET_SERVICE, "reset")


# --------------------------------------------------------------------------- watch

def _feed(session, state, namespace: str) -> None:
    """Subscriptions that keep ``state`` current: telemetry raw (decoded only at refresh, so
    1 kHz topics cost a callback, not a deserialization), status decoded."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from .ros_session import STATUS_TOPIC, full_name

    types = {"rope_force": WrenchStamped, "girder_moment": WrenchStamped,
             "shaft_torques": JointState, "brake_torques": JointState,
             "joint_states": JointState}
    latest: dict[str, bytes] = {}

    def raw_callback(topic):
        def cb(data):
            latest[topic] = bytes(data)
            state.count(topic)
        return cb

    # best effort: a slow terminal must not make the real-time node resend anything
    telemetry_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    for topic, cls in types.items():
        session.node.create_subscription(cls, full_name(namespace, topic), raw_callback(topic),
                                         telemetry_qos, raw=True)

    def on_status(msg):
        state.set_status({st.name: (st.level[0] if isinstance(st.level, bytes) else
                                    int(st.level), st.message,
                                    [(kv.key, kv.value) for kv in st.values])
                          for st in msg.status})

    session.subscribe(DiagnosticArray, full_name(namespace, STATUS_TOPIC), on_status)
    return lambda: _decode_latest(state, latest, types)


def _decode_latest(state, latest, types) -> None:
    from rclpy.serialization import deserialize_message

    from .watch_view import joint_state_rows

    for topic, data in list(latest.items()):
        msg = deserialize_message(data, types[topic])
        if topic == "rope_force":
            rows = [("rope force", msg.wrench.force.z, "N")]
        elif topic == "girder_moment":
            rows = [("girder moment", msg.wrench.torque.x, "N m")]
        else:
            rows = joint_state_rows(topic, list(msg.name), list(msg.position),
                                    list(msg.velocity), list(msg.effort))
        state.set_telemetry(topic, rows)


def run_watch(args) -> int:
    from .watch_view import WatchState, render

    _check(args)
    if args.interval <= 0:
        raise CliError(f"--interval {args.interval:g}: must be > 0 seconds")
    screens = 1 if args.once else args.count
    if screens < 0:
        raise CliError(f"--count {args.count}: must be >= 0")
    tty = sys.stdout.isatty()
    state = WatchState(args.namespace)
    with _session() as session:
        decode = _feed(session, state, args.namespace)
        deadline = time.monotonic() + args.timeout
        while True:  # the first screen waits for a status and some telemetry
            decode()
            if state.complete():
                break
            if time.monotonic() > deadline:
                what = ("no status message" if not state.status else "no telemetry")
                raise _no_node(args, what)
            time.sleep(0.02)
        _check_single(session, args, "watch")
        shown = 0
        try:
            while True:
                decode()
                text = render(state)
                sys.stdout.write((CLEAR_SCREEN if tty else "") + text + "\n"
                                 + ("" if tty else "\n"))
                sys.stdout.flush()
                shown += 1
                if screens and shown >= screens:
                    break
                time.sleep(args.interval)  # the refresh period of a display, not a wait
        except KeyboardInterrupt:
            info("")
    return EXIT_OK
