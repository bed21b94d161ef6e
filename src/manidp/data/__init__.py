"""Demonstration data: episode files, readers for robot datasets, synthetic manipulability demos."""

from manidp.data.bme_npz import BMEDemos, load_bme_npz, save_bme_npz
from manidp.data.dataset import EpisodeWindows, episode_files, load_episode, split_episodes
from manidp.data.episodes import read_qpos, synthetic_joint_trajectory, write_episode
from manidp.data.normalizer import MinMaxNormalizer
from manidp.data.synthetic_bme import SCENARIOS, SyntheticBMEConfig, synthesize_bme_demos

__all__ = [
    "SCENARIOS",
    "BMEDemos",
    "EpisodeWindows",
    "MinMaxNormalizer",
    "SyntheticBMEConfig",
    "episode_files",
    "load_bme_npz",
    "load_episode",
    "read_qpos",
    "save_bme_npz",
    "split_episodes",
    "synthesize_bme_demos",
    "synthetic_joint_trajectory",
    "write_episode",
]
