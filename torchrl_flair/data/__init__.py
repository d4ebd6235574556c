"""torchrl_flair.data."""
