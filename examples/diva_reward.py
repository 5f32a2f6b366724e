"""DiVA's value as a reward: record naive runs, train DiVA on them (no reward), then train
PPO on DiVA's value instead of the env's reward (``mode="replace"``: reward-free RL) or on
top of it (``mode="shaping"``).

    python examples/diva_reward.py --timesteps 20000 --mode shaping
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

import diva_gym  # noqa: F401  (registers the envs)
from diva.experiments.recording import record_logs
from diva.method.selection import select_pipeline
from diva.rl.wrappers import DivaReward, KeypointFeatures, ValueScale
from diva.sources.read import read_trajectories


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--runs", type=int, default=11, help="naive runs of each protocol")
    parser.add_argument("--steps", type=int, default=128, help="frames of each naive run")
    parser.add_argument("--mode", choices=("shaping", "replace"), default="shaping")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        record_logs(Path(tmp) / "logs", args.runs, args.steps, seed=0)
        naive = read_trajectories([Path(tmp) / "logs"])
    model = select_pipeline(naive, "paper").model  # from the logs alone
    scale = ValueScale.from_trajectories(model, naive)  # V's scale along the naive runs

    def env():
        follow = gym.make("DiVAFollow-v0", max_episode_steps=300)
        return KeypointFeatures(DivaReward(follow, model, scale, args.mode))

    agent = PPO("MlpPolicy", env(), n_steps=128, batch_size=64, seed=0, verbose=0)
    agent.learn(total_timesteps=args.timesteps)
    evaluation = KeypointFeatures(gym.make("DiVAFollow-v0", max_episode_steps=300))  # the env's own reward
    mean, _ = evaluate_policy(agent, evaluation, n_eval_episodes=args.episodes)
    print(f"PPO with DiVA's value ({args.mode}) after {args.timesteps} steps: {mean:.1f} follow steps")


if __name__ == "__main__":
    main()
