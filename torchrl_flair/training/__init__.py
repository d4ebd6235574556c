"""Training: the PPO generator on learned rewards, and the AIRL trainer."""

from torchrl_flair.training.airl import AIRLResult, AIRLTrainer, demo_kl_floor, policy_kl
from torchrl_flair.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_flair.training.config import AIRLConfig
from torchrl_flair.training.generator import PPOConfig, PPOGenerator, prototype_actor

__all__ = [
    "AIRLConfig",
    "AIRLResult",
    "AIRLTrainer",
    "CheckpointError",
    "PPOConfig",
    "PPOGenerator",
    "demo_kl_floor",
    "load_checkpoint",
    "policy_kl",
    "prototype_actor",
    "save_checkpoint",
]
