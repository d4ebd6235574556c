"""torchrl_flair.modules."""
