"""``diva sim-ros``: the simulated lab as a ROS 1 robot, for tests and for users without one.

It publishes the follower's camera (``sensor_msgs/Image``, mono8, 320 x 240) and takes
``geometry_msgs/Twist`` commands, in lock-step: it publishes a frame, waits for the
command that answers it, maps the command to the nearest action of its action set
(:meth:`diva.robot.ros_node.Speeds.action_of`), steps the env (``DiVAFollow-v0``, 0.5 s of
simulated time) and publishes the next frame. The frames are stamped with the simulated
time (:class:`SimClock`), which goes on across episodes with a pause of
``EPISODE_PAUSE_S`` after each: a bag recorded from the camera topic reads back as one
run per episode (:mod:`diva.sources.ros_bags` splits at pauses longer than 1 s). An episode over ROS
is therefore the episode of ``diva run`` with the same seed. The ground truth goes on a
topic of its own (``std_msgs/String``, one JSON object a step), for evaluation only.

A zero command with the paper's actions (which have no STOP) halts the robot: the sim
waits for the next command without stepping. With no command for ``cmd_timeout``
seconds, the robot stops and the sim ends (a node that died cannot stop the robot; the
sim's own timeout does).
"""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from arena.actions import action_set
from diva.errors import LogError
from diva.robot.ros_node import Speeds, check_master, import_ros

TRUTH_KEYS = ("visible", "leader_bearing", "leader_distance", "gt_action", "follow_steps")
STEP_S = 0.5  # simulated seconds a step (DiVAFollow-v0's control step)
EPISODE_PAUSE_S = 5.0  # simulated seconds after an episode's last step before the next's first frame


class SimClock:
    """The simulated time stamped on the frames (s): the first episode's first frame at
    ``EPISODE_PAUSE_S`` (a zero stamp means "no stamp" to a bag reader), ``STEP_S`` a
    step, and ``EPISODE_PAUSE_S`` more before each later episode."""

    def __init__(self) -> None:
        self.start = EPISODE_PAUSE_S

    def at(self, steps: int) -> float:
        """The stamp of the frame after ``steps`` steps of this episode."""
        return self.start + STEP_S * steps

    def next_episode(self, steps: int) -> None:
        """Move on past this episode, which took ``steps`` steps."""
        self.start = self.at(steps) + EPISODE_PAUSE_S


@dataclass(frozen=True)
class SimSettings:
    """The episodes (as ``diva run`` takes them) and the topics: image, cmd, truth;
    cmd_timeout: seconds without a command after which the robot stops and the sim ends;
    wait: seconds to wait for a node to connect."""

    episodes: int = 5
    seed: int = 10_000
    max_steps: int = 300
    actions: str = "speed"
    leader: str = "braitenberg"
    layout: str | None = "lab"
    image: str = "camera/image_raw"
    cmd: str = "cmd_vel"
    truth: str = "diva_sim/ground_truth"
    cmd_timeout: float = 2.0
    wait: float = 60.0


class _Robot:
    """The sim's ROS side: the camera and ground-truth publishers and the command queue."""

    def __init__(self, rospy: Any, settings: SimSettings) -> None:
        from geometry_msgs.msg import Twist
        from sensor_msgs.msg import Image
        from std_msgs.msg import String

        self.rospy, self.Image, self.String = rospy, Image, String
        self.commands: queue.Queue = queue.Queue()
        self.camera = rospy.Publisher(settings.image, Image, queue_size=2)
        self.truth = rospy.Publisher(settings.truth, String, queue_size=10)
        self.cmd = rospy.Subscriber(
            settings.cmd, Twist, lambda m: self.commands.put((m.linear.x, m.angular.z))
        )
        self.frames = 0

    def wait_for_node(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while self.camera.get_num_connections() < 1 or self.cmd.get_num_connections() < 1:
            if time.monotonic() > deadline:
                raise LogError(
                    f"no node subscribed to the camera and published commands within {seconds:g} s"
                )
            time.sleep(0.05)
        time.sleep(0.3)  # let a node's first (zero) command arrive, then forget it
        while not self.commands.empty():
            self.commands.get_nowait()

    def show(self, obs, sim_time: float) -> None:
        image = self.Image(height=240, width=320, encoding="mono8", is_bigendian=0, step=320)
        image.header.seq, image.header.frame_id = self.frames, "camera"
        image.header.stamp = self.rospy.Time.from_sec(sim_time)
        image.data = obs[:, :, 0].tobytes()
        self.camera.publish(image)
        self.frames += 1

    def tell(self, record: dict) -> None:
        self.truth.publish(self.String(data=json.dumps(record)))


def run_sim(settings: SimSettings, speeds: Speeds, emit: Callable[[dict], None]) -> dict:
    """Run ``settings.episodes`` seeded episodes over ROS; ``emit`` gets one record an
    episode and a last one (``"event": "end"``) that says why it ended and the robot's last
    command. Returns that last record."""
    import gymnasium as gym

    import diva_gym  # noqa: F401  (registers the envs)

    rospy = import_ros()
    check_master()
    rospy.init_node("diva_sim", anonymous=True, disable_signals=True)
    robot = _Robot(rospy, settings)
    env = gym.make(
        "DiVAFollow-v0",
        max_episode_steps=settings.max_steps,
        leader=settings.leader,
        layout=settings.layout,
        actions=settings.actions,
    )
    try:
        robot.wait_for_node(settings.wait)
        end = _episodes(env, robot, settings, speeds, emit)
    finally:
        env.close()
        rospy.signal_shutdown("diva sim-ros ended")
    emit(end)
    return end


def _episodes(env, robot: _Robot, settings: SimSettings, speeds: Speeds, emit) -> dict:
    actions = action_set(settings.actions)
    last = {"linear": 0.0, "angular": 0.0}
    received: set[tuple[float, float]] = set()  # every distinct command, to check their bounds
    clock = SimClock()
    for k in range(settings.episodes):
        seed = settings.seed + k
        obs, info = env.reset(seed=seed)
        steps = 0
        robot.show(obs, clock.at(0))
        while True:
            try:
                linear, angular = robot.commands.get(timeout=settings.cmd_timeout)
            except queue.Empty:
                reason = f"no command for {settings.cmd_timeout:g} s: the sim stopped the robot"
                return {"event": "end", "reason": reason, "last_received": last, "received": sorted(received)}
            last = {"linear": float(linear), "angular": float(angular)}
            received.add((float(linear), float(angular)))
            action = speeds.action_of(linear, angular, actions)
            if action is None:  # a zero command and no STOP: the robot halts, nothing steps
                emit({"event": "halt", "episode": k, "step": steps})
                continue
            obs, _, terminated, truncated, info = env.step(int(action))
            steps += 1
            robot.tell({"episode": k, "step": steps, **{key: info[key] for key in TRUTH_KEYS}})
            if terminated or truncated:
                break
            robot.show(obs, clock.at(steps))
        clock.next_episode(steps)
        emit({"episode": k, "seed": seed, "follow_steps": int(info["follow_steps"]), "steps": steps})
    reason = f"{settings.episodes} episodes done"
    return {"event": "end", "reason": reason, "last_received": last, "received": sorted(received)}
