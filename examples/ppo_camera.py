"""PPO on DiVAFollow-v0's camera: the 84 x 84 frame, four stacked, SB3's CnnPolicy.

python examples/ppo_camera.py --timesteps 20000
"""

from __future__ import annotations

import argparse

from gymnasium.wrappers import ResizeObservation
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecFrameStack


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    args = parser.parse_args()

    def env(n: int, seed: int):
        vec = make_vec_env(
            "diva_gym:DiVAFollow-v0",
            n_envs=n,
            seed=seed,
            env_kwargs={"max_episode_steps": 300},
            wrapper_class=lambda e: ResizeObservation(e, (84, 84)),
        )
        return VecFrameStack(vec, 4)

    model = PPO("CnnPolicy", env(2, 0), n_steps=128, batch_size=64, seed=0, verbose=0)
    model.learn(total_timesteps=args.timesteps)
    mean, std = evaluate_policy(model, env(1, 10_000), n_eval_episodes=args.episodes)
    print(
        f"PPO on the camera after {args.timesteps} steps: a return of {mean:.1f} +- {std:.1f} (follow steps)"
    )


if __name__ == "__main__":
    main()
