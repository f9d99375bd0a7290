"""Plays recorded scans, odometry and a global plan (CDR bytes, one JSON object a line:
{"kind": "scan"|"odom"|"plan", "hex": ...}) into the planner node, lock-stepped: after each
odometry it waits for the TwistStamped stamped with that odometry's stamp. Prints every
TwistStamped it received (stamp in ns, v, omega)."""

import json
import sys
import time

import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan

from common import LATCHED, RELIABLE, RELIABLE_DEEP, done, fail, spin_for, wait_matched

events = [json.loads(line) for line in open(sys.argv[1]) if line.strip()]
rclpy.init()
node = rclpy.create_node("dyna_lflh_player")
pubs = {
    "scan": node.create_publisher(LaserScan, "scan", RELIABLE),
    "odom": node.create_publisher(Odometry, "odom", RELIABLE),
    "plan": node.create_publisher(Path, "plan", LATCHED),
}
got = []


def on_cmd(m):
    got.append(
        (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.twist.linear.x, m.twist.angular.z)
    )


node.create_subscription(TwistStamped, "cmd_vel", on_cmd, RELIABLE_DEEP)
wait_matched(node, list(pubs.values()), "/cmd_vel")
plan = [e for e in events if e["kind"] == "plan"]
for e in plan:
    pubs["plan"].publish(bytes.fromhex(e["hex"]))
spin_for(node, 0.5)
odoms = 0
started = time.monotonic()
for e in events:
    if e["kind"] == "plan":
        continue
    raw = bytes.fromhex(e["hex"])
    pubs[e["kind"]].publish(raw)
    if e["kind"] == "odom":
        odoms += 1
        m = deserialize_message(raw, Odometry)
        want = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if not spin_for(node, 10.0, lambda: any(c[0] == want for c in got)):
            fail("no command answered the odometry stamped %d ns within 10 s" % want)
spin_for(node, 0.3)
done({"commands": got, "odoms": odoms, "wall_s": time.monotonic() - started})
