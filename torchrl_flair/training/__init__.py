"""torchrl_flair.training."""
