"""torchrl_flair: FLAIR (Fast Lifelong Adaptive Inverse RL from Demonstrations) on TorchRL."""

__version__ = "0.1.0.dev0"
