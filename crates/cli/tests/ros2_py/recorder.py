"""Records the simulator's topics for one episode: counts and header stamps of each, so the
test can check message types (a subscription of the wrong type receives nothing) and rates in
simulated time. Ends when no message has come for 3 s after the first."""

import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import MarkerArray

from common import LATCHED, RELIABLE_DEEP, done, spin_for
from rclpy.qos import QoSProfile, ReliabilityPolicy

rclpy.init()
node = rclpy.create_node("dyna_lflh_recorder")
seen = {}
last = [None]


def ns(t):
    return t.sec * 1_000_000_000 + t.nanosec


def keep(topic, stamp_ns, extra=None):
    seen.setdefault(topic, []).append(stamp_ns)
    if extra is not None:
        seen.setdefault(topic + ":extra", []).append(extra)
    last[0] = time.monotonic()


node.create_subscription(Clock, "/clock", lambda m: keep("/clock", ns(m.clock)), RELIABLE_DEEP)
node.create_subscription(
    LaserScan, "scan", lambda m: keep("scan", ns(m.header.stamp), len(m.ranges)), RELIABLE_DEEP
)
node.create_subscription(
    Odometry, "odom", lambda m: keep("odom", ns(m.header.stamp), m.header.frame_id + ">" + m.child_frame_id), RELIABLE_DEEP
)
node.create_subscription(
    Path, "plan", lambda m: keep("plan", ns(m.header.stamp), len(m.poses)), LATCHED
)
node.create_subscription(
    PoseStamped, "goal_pose", lambda m: keep("goal_pose", ns(m.header.stamp)), LATCHED
)
node.create_subscription(
    MarkerArray,
    "obstacles",
    lambda m: keep("obstacles", ns(m.markers[0].header.stamp) if m.markers else 0, len(m.markers)),
    RELIABLE_DEEP,
)
node.create_subscription(
    TwistStamped, "cmd_vel", lambda m: keep("cmd_vel", ns(m.header.stamp)), RELIABLE_DEEP
)
print("ready", flush=True)
start = time.monotonic()
while True:
    rclpy.spin_once(node, timeout_sec=0.01)
    if last[0] is not None and time.monotonic() - last[0] > 3.0:
        break
    if time.monotonic() - start > 240:
        break
done({k: v for k, v in seen.items()})
