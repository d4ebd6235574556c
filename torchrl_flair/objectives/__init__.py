"""torchrl_flair.objectives."""
