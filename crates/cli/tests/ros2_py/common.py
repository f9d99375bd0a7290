"""Shared by the rclpy test nodes: waiting for discovery, spinning for a while, printing a
JSON result on the last line of stdout."""

import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

RELIABLE = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
)
RELIABLE_DEEP = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
)
LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)


def spin_for(node, seconds, until=None):
    """Spins `node` for `seconds`, or until `until()` is true; returns whether it became true."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.005)
        if until is not None and until():
            return True
    return until is not None and until()


def wait_matched(node, pubs, cmd_topic, seconds=30.0):
    """Waits until every publisher has a subscriber and `cmd_topic` a publisher."""
    ok = spin_for(
        node,
        seconds,
        lambda: all(p.get_subscription_count() > 0 for p in pubs)
        and node.count_publishers(cmd_topic) > 0,
    )
    if not ok:
        fail("the planner node was not discovered within %.0f s" % seconds)
    # Matching is per pair of endpoints: give the rest a moment.
    spin_for(node, 0.5)


def fail(why):
    print(json.dumps({"error": why}))
    sys.exit(1)


def done(result):
    print(json.dumps(result))
