"""torchrl_flair.objectives: the FLAIR reward-learning losses (TorchRL ``LossModule`` s).

* :class:`AIRLLoss` — state-only AIRL discriminator cross-entropy with output-L2 terms.
* :class:`MSRDLoss` — the same with the MSRD reward ``R_task + R_m``; its task-head gradient is
  collected by a :class:`TaskGradientAccumulator` and applied once per epoch.
* :class:`BCDLoss` — Between-Class Discrimination on the strategy rewards.
"""

from torchrl_flair.objectives.airl import AIRLLoss
from torchrl_flair.objectives.bcd import BCD_FORMS, BCDLoss
from torchrl_flair.objectives.msrd import MSRDLoss, TaskGradientAccumulator

__all__ = ["BCD_FORMS", "AIRLLoss", "BCDLoss", "MSRDLoss", "TaskGradientAccumulator"]
