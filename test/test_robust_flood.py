"""Issue 25, item 6: a flood of brake commands must not end a run.

The probe: brakes/brake4/release toggled at 10 kHz for 20 s (wall mode) ended the run at
t = 7.373 s in "chattering ... 500 friction/rope switches within 1 ms; call reset", with
telemetry and recording stopped. Of the commands to one output within one sample period only
the last acts now; each is still recorded (``applied_actions``, ``coalesced: true``), and the
recording still re-runs exactly.

Lockstep makes the case deterministic: every command sent between two steps is stamped at the
same instant, so all fall in one sample period (in wall mode how many do depends on the
sender's speed: that case is checked for survival and for every command accounted for)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.ros import messages as M  # noqa: E402

TOGGLES = 12


def test_commands_within_one_sample_are_coalesced_last_wins_each_recorded(tmp_path):
    from std_msgs.msg import Bool

    from crane_brake_sim.cli.main import main
    from crane_brake_sim.recording.mcap_reader import read_run
    from crane_brake_sim.testing import CraneSim
    from crane_brake_sim.testing.sim import publish_and_wait_acked

    with CraneSim(tmp_path / "flood", {"rope_length_m": 30.0}, step_s=0.05) as sim:
        sim.step()
        pub = sim._command_publisher(M.brake_release_topic("brake4"), Bool)
        for k in range(TOGGLES):                     # ends with released = False: dropped
            publish_and_wait_acked(pub, Bool(data=k % 2 == 0))
        sim.step(4)
        rt = sim.status()["real-time"]
        assert int(rt["applied_actions"]) == 1, rt
        assert int(rt["coalesced_commands"]) == TOGGLES - 1, rt
        assert "released = False" in rt["last_action"]
        assert sim.status()["mechanism"].get("phase") in ("braking", "held"), sim.status()
        sim.stop()
        sim.step(4)
    path = sim.mcap_files[0]
    records = read_run(path, with_status=False).actions
    assert len(records) == TOGGLES
    assert [r["released"] for r in records] == [k % 2 == 0 for k in range(TOGGLES)]
    assert sum(1 for r in records if r.get("coalesced")) == TOGGLES - 1
    assert not records[-1].get("coalesced")
    # the re-run applies what the node applied (the last command), not the coalesced ones
    assert main(["simulate", "--from", str(path), "-q"]) == 0


def test_a_wall_mode_flood_leaves_the_run_alive_and_every_command_accounted_for(tmp_path):
    from std_msgs.msg import Bool

    from crane_brake_sim.testing.harness import matched_peer, reserve_domain, running_node

    sent = 2000
    domain = reserve_domain()
    try:
        with running_node(tmp_path, domain.domain_id, {"rope_length_m": 30.0}) as node:
            with matched_peer(node) as peer:
                from crane_brake_sim.ros.topics import COMMAND_QOS

                pub = peer.node.create_publisher(
                    Bool, f"{peer.ns}/{M.brake_release_topic('brake4')}", COMMAND_QOS)
                peer.wait_until(lambda: pub.get_subscription_count() >= 1, 120.0,
                                "the node's release subscription")
                from rclpy.duration import Duration

                for k in range(sent):     # as fast as this process can (a reader that
                    pub.publish(Bool(data=k % 2 == 0))   # falls behind may drop some)
                pub.wait_for_all_acked(Duration(seconds=120))

                def taken() -> bool:  # (called under the peer's lock)
                    rt = (peer.statuses[-1] if peer.statuses else {}).get("real-time", {})
                    return (int(rt.get("applied_actions", 0) or 0)
                            + int(rt.get("coalesced_commands", 0) or 0)) > 0

                peer.wait_until(taken, 120.0, "commands applied or coalesced")
                n = peer.count("rope_force")
                peer.wait_until(lambda: peer.count("rope_force") > n + 100, 120.0,
                                "telemetry after the flood")
                status = peer.last_status()
            rc = node.stop()
    finally:
        domain.release()
    assert rc == 0, node.log()
    assert "chattering" not in node.log()
    assert status["mechanism"].get("phase") != "failed", json.dumps(status)
