"""Drives the planner node (timer trigger) with fresh scans and odometry, then: stops the
inputs (the stop must come once the newest scan is 0.5 s old), and sends bad messages one by
one (a NaN in odometry, in the scan's geometry, in the plan, in the goal), each followed by
good data: the node must stop at once and drive again after. Prints the timings."""

import math
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import LaserScan

from common import LATCHED, RELIABLE, RELIABLE_DEEP, done, fail, spin_for, wait_matched

rclpy.init()
node = rclpy.create_node("dyna_lflh_watchdog")
scan_pub = node.create_publisher(LaserScan, "scan", RELIABLE)
odom_pub = node.create_publisher(Odometry, "odom", RELIABLE)
plan_pub = node.create_publisher(Path, "plan", LATCHED)
goal_pub = node.create_publisher(PoseStamped, "goal_pose", RELIABLE)
cmds = []
node.create_subscription(
    TwistStamped,
    "cmd_vel",
    lambda m: cmds.append((time.monotonic(), m.twist.linear.x, m.twist.angular.z)),
    RELIABLE_DEEP,
)
wait_matched(node, [scan_pub, odom_pub, plan_pub], "/cmd_vel")


def stamp(m):
    t = node.get_clock().now().to_msg()
    m.header.stamp = t
    return m


def scan(nan_geometry=False):
    m = LaserScan()
    m.header.frame_id = "laser"
    m.angle_min = -2.356
    m.angle_max = 2.356
    m.angle_increment = float("nan") if nan_geometry else 4.712 / 719
    m.scan_time = 0.1
    m.range_min = 0.1
    m.range_max = 30.0
    m.ranges = [float("inf")] * 720
    return stamp(m)


def odom(nan=False):
    m = Odometry()
    m.header.frame_id = "odom"
    m.child_frame_id = "base_link"
    m.pose.pose.position.x = float("nan") if nan else 0.0
    m.pose.pose.orientation.w = 1.0
    return stamp(m)


def path(nan=False):
    m = Path()
    m.header.frame_id = "odom"
    for k in range(21):
        p = PoseStamped()
        p.header.frame_id = "odom"
        p.pose.position.x = float("nan") if (nan and k == 10) else 0.5 * k
        p.pose.orientation.w = 1.0
        m.poses.append(p)
    return stamp(m)


def drive(seconds):
    """Fresh scans and odometry at 10 Hz; returns when the last was sent."""
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        scan_pub.publish(scan())
        odom_pub.publish(odom())
        last = time.monotonic()
        spin_for(node, 0.1)
    return last


def first(pred, after, within):
    """Time (s after `after`) of the first command after `after` matching `pred`."""
    spin_for(node, within, lambda: any(t > after and pred(v, w) for t, v, w in cmds))
    for t, v, w in cmds:
        if t > after and pred(v, w):
            return t - after
    return None


moving = lambda v, w: v > 0.05
zero = lambda v, w: v == 0.0 and w == 0.0

plan_pub.publish(path())
spin_for(node, 0.3)
drive(1.5)
if first(moving, time.monotonic() - 1.0, 0.5) is None:
    fail("the node never drove on fresh inputs")
result = {}
# Stale: no more inputs after `last`.
last = drive(0.5)
stop_after = first(zero, last, 1.5)
result["stale_stop_after_s"] = stop_after
# The commands between the last scan and the stop all drive (no stop before the limit).
result["zero_before_limit"] = any(t > last and t < last + 0.45 and zero(v, w) for t, v, w in cmds)
bad = {}
for name, send in [
    ("odometry", lambda: odom_pub.publish(odom(nan=True))),
    ("scan", lambda: scan_pub.publish(scan(nan_geometry=True))),
    ("plan", lambda: plan_pub.publish(path(nan=True))),
    ("goal", None),
]:
    drive(1.0)
    t0 = time.monotonic()
    if name == "goal":
        g = PoseStamped()
        g.header.frame_id = "odom"
        g.pose.position.x = float("nan")
        goal_pub.publish(stamp(g))
    else:
        send()
    stopped = first(zero, t0, 1.0)
    if name == "plan":
        plan_pub.publish(path())
    if name == "goal":
        g = PoseStamped()
        g.header.frame_id = "odom"
        g.pose.position.x = 10.0
        g.pose.orientation.w = 1.0
        goal_pub.publish(stamp(g))
    # Good data again: driving again.
    t1 = time.monotonic()
    drive(1.0)
    resumed = first(moving, t1, 0.5)
    bad[name] = {"stop_after_s": stopped, "resumed_after_s": resumed}
result["bad"] = bad
result["commands"] = len(cmds)
done(result)
