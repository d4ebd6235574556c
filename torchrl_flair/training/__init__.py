"""Training: the PPO generator on learned rewards, and the AIRL trainer."""

from torchrl_flair.training.generator import PPOConfig, PPOGenerator, prototype_actor

__all__ = ["PPOConfig", "PPOGenerator", "prototype_actor"]
