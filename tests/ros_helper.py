"""A stand-in robot for the ROS tests, run as ``python -m tests.ros_helper``: it prints every
Twist of /cmd_vel as a JSON line, and with ``--encoding`` publishes 240 x 320 images of
that encoding on /camera/image_raw five times a second: unstamped, or stamped ``--stamp-age``
seconds before ROS's clock, and latched with ``--latch``."""

from __future__ import annotations

import argparse
import json
import sys
import time

import rospy
from geometry_msgs.msg import Twist
from sensor_msgs.msg import Image


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--encoding", help="publish images of this encoding (mono8, 16UC1, ...)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--stamp-age", type=float, help="stamp each image this many s in the past")
    parser.add_argument("--latch", action="store_true", help="latch the image topic")
    args = parser.parse_args()
    rospy.init_node("diva_test_robot", anonymous=True, disable_signals=True)

    def heard(twist: Twist) -> None:
        print(json.dumps({"linear": twist.linear.x, "angular": twist.angular.z}), flush=True)

    rospy.Subscriber("/cmd_vel", Twist, heard)
    camera = rospy.Publisher("/camera/image_raw", Image, queue_size=1, latch=args.latch)
    print(json.dumps({"ready": True}), flush=True)
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        if args.encoding:
            depth = 2 if "16" in args.encoding else 1
            image = Image(height=240, width=320, encoding=args.encoding, is_bigendian=0, step=320 * depth)
            image.data = bytes(240 * 320 * depth)
            if args.stamp_age is not None:
                image.header.stamp = rospy.Time.from_sec(rospy.get_time() - args.stamp_age)
            camera.publish(image)
        time.sleep(0.2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
