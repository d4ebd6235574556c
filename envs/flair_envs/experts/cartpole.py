"""Swing-up style experts for ``make_env("dmc/cartpole-swingup")``.

Observation (dm-control ``cartpole`` with a flat observation, read from
``dm_control/suite/cartpole.py``: ``position = [cart x, xmat zz, xmat xz]`` then ``velocity =
qvel``): ``[cart x, cos(angle), sin(angle), cart velocity, pole angular velocity]``, with
``angle = 0`` upright and a positive angle tilting the pole towards ``+x``. Action: cart force
command in ``[-1, 1]`` (gear 10), 0.01 s per step; the track is ``|x| < 1.8``.

The controller blends two laws with a smooth switch ``w = sigmoid((cos(angle) - catch_cos) /
0.03)``:

* swing-up (``w ≈ 0``): energy pumping ``clamp(pump_gain * (E - E_up - 0.05) *
  tanh(5 angle_dot cos(angle)), ±pump_strength)`` (Åström–Furuta, ``E`` the pole's energy,
  ``E_up`` its value upright at rest), plus a weak spring ``-centre_gain * (x - position)``,
  plus a kick ``0.6 * direction`` while the pole hangs nearly still, which fixes the side the
  first swing goes to (and so the side the pole arrives from);
* balance (``w ≈ 1``): LQR state feedback around ``x = position``, upright.

``pump_strength`` sets how many swings the swing-up takes; ``direction`` mirrors the whole
trajectory; ``position`` shifts where the cart swings and balances.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from flair_envs.experts.actor import ScriptedExpert

__all__ = ["CARTPOLE_STYLES", "CartpoleSwingupExpert", "cartpole_swingup_styles"]

#: LQR gains ``K`` (``u = -K s``, ``s = [x - position, angle, x_dot, angle_dot]``) of the
#: dm-control model linearised at upright, ``Q = diag(1, 10, 0.1, 0.1)``, ``R = 1``.
CARTPOLE_GAINS = (-0.927, -7.443, -1.135, -1.816)
_POLE_INERTIA = 0.0344  # about the hinge: 0.00942 + 0.1 * 0.5**2 (kg m²)
_POLE_MGL = 0.1 * 9.81 * 0.5  # m g l_com of the pole (J)
_ENERGY_MARGIN = 0.05  # pump to slightly above the upright energy (J)
_KICK = 0.6  # size of the kick that picks the first swing's side
_KICK_SPEED = 1.0  # rad/s: the kick fades out as the pole picks up speed
_SWITCH_WIDTH = 0.03

#: The fixed table behind :func:`cartpole_swingup_styles`: ``name -> keyword arguments``.
CARTPOLE_STYLES: dict[str, dict[str, float]] = {
    "right-fast": {"direction": 1.0},
    "left-fast": {"direction": -1.0},
    "right-gentle": {
        "direction": 1.0,
        "pump_strength": 0.35,
        "centre_gain": 0.3,
        "centre_damping": 0.1,
    },
    "left-gentle": {
        "direction": -1.0,
        "pump_strength": 0.35,
        "centre_gain": 0.3,
        "centre_damping": 0.1,
    },
    "right-offset": {"direction": 1.0, "position": 0.3},
    "left-offset": {"direction": -1.0, "position": -0.3},
}


class CartpoleSwingupExpert(ScriptedExpert):
    """Energy-pumping swing-up followed by LQR balancing, with style parameters.

    Args:
        direction: ``+1`` kicks the first swing towards ``+x``, ``-1`` towards ``-x`` (any
            value in between scales the kick).
        pump_strength: cap on the pumping command (fewer swings when larger).
        pump_gain: energy-error gain of the pump before the cap.
        position: cart position the swing-up is centred on and the balance holds.
        centre_gain: spring towards ``position`` during the swing-up.
        centre_damping: damping of the cart velocity during the swing-up.
        catch_cos: ``cos(angle)`` at which the blend is half swing-up, half balance.
        gains: four LQR balance gains.
        std: exploration std; ``None`` gives ``0.1``.
        name: style name.

    Examples:
        >>> import torch
        >>> from torchrl_flair.envs import make_env
        >>> from flair_envs.experts import CartpoleSwingupExpert, expert_actor
        >>> env = make_env("dmc/cartpole-swingup", seed=0)
        >>> actor = expert_actor(CartpoleSwingupExpert(direction=-1.0))
        >>> _ = torch.manual_seed(0)
        >>> td = env.rollout(400, actor, break_when_any_done=False)
        >>> bool(td["observation"][-50:, 1].min() > 0.95)  # upright after the swing-up
        True
    """

    env_name = "dmc/cartpole-swingup"
    observation_dim = 5
    action_dim = 1
    style_keys = (
        "direction",
        "pump_strength",
        "pump_gain",
        "position",
        "centre_gain",
        "centre_damping",
        "catch_cos",
        "gains",
    )

    direction: Tensor
    pump_strength: Tensor
    pump_gain: Tensor
    position: Tensor
    centre_gain: Tensor
    centre_damping: Tensor
    catch_cos: Tensor
    gains: Tensor

    def __init__(
        self,
        *,
        direction: float = 1.0,
        pump_strength: float = 0.5,
        pump_gain: float = 5.0,
        position: float = 0.0,
        centre_gain: float = 0.5,
        centre_damping: float = 0.0,
        catch_cos: float = 0.85,
        gains: Sequence[float] | Tensor = CARTPOLE_GAINS,
        std: float | None = None,
        name: str = "",
    ) -> None:
        super().__init__(action_low=-1.0, action_high=1.0, std=std, name=name)
        if pump_strength <= 0 or pump_gain <= 0:
            raise ValueError("pump_strength and pump_gain must be positive")
        if not -1.0 < catch_cos < 1.0:
            raise ValueError(f"catch_cos must be in (-1, 1), got {catch_cos}")
        k = torch.as_tensor(gains, dtype=torch.float32).reshape(-1)
        if k.shape != (4,):
            raise ValueError(f"gains must have 4 entries, got shape {tuple(k.shape)}")
        self._register_style(
            direction=direction,
            pump_strength=pump_strength,
            pump_gain=pump_gain,
            position=position,
            centre_gain=centre_gain,
            centre_damping=centre_damping,
            catch_cos=catch_cos,
            gains=k,
        )

    def mean(self, observation: Tensor) -> Tensor:
        """Cart force command (``[..., 1]``)."""
        x, cos, sin, x_dot, angle_dot = observation.unbind(-1)
        angle = torch.atan2(sin, cos)
        energy = 0.5 * _POLE_INERTIA * angle_dot**2 + _POLE_MGL * (cos - 1.0)
        pump = self.pump_gain * (energy - _ENERGY_MARGIN) * torch.tanh(5.0 * angle_dot * cos)
        pump = torch.maximum(torch.minimum(pump, self.pump_strength), -self.pump_strength)
        hanging = torch.sigmoid((-cos - 0.95) / 0.01)
        kick = _KICK * self.direction * torch.exp(-((angle_dot / _KICK_SPEED) ** 2)) * hanging
        swing = pump + kick - self.centre_gain * (x - self.position) - self.centre_damping * x_dot
        state = torch.stack([x - self.position, angle, x_dot, angle_dot], dim=-1)
        balance = -(state * self.gains).sum(-1)
        w = torch.sigmoid((cos - self.catch_cos) / _SWITCH_WIDTH)
        return (w * balance + (1.0 - w) * swing).unsqueeze(-1)


def cartpole_swingup_styles(
    n: int = 6, seed: int = 0, *, std: float | None = None
) -> list[CartpoleSwingupExpert]:
    """``n`` distinct cartpole swing-up styles.

    The first ``min(n, 6)`` are the fixed table :data:`CARTPOLE_STYLES` (``seed`` does not
    change them). Styles beyond 6 are drawn from ``seed``: ``direction = ±1``, ``pump_strength
    ~ U(0.35, 0.6)``, ``position = direction * U(0, 0.3)`` (an offset against the first swing
    can run the cart into the end of the track during the catch).

    Args:
        n: number of styles.
        seed: seed of the extra draws.
        std: exploration std of every expert (``None``: 0.1).

    Returns:
        A list of :class:`CartpoleSwingupExpert`.

    Examples:
        >>> from flair_envs.experts import cartpole_swingup_styles
        >>> [e.name for e in cartpole_swingup_styles(2)]
        ['right-fast', 'left-fast']
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    experts = [
        CartpoleSwingupExpert(**kwargs, std=std, name=name)
        for name, kwargs in list(CARTPOLE_STYLES.items())[:n]
    ]
    gen = torch.Generator().manual_seed(int(seed))
    for i in range(len(experts), n):
        u = torch.rand(3, generator=gen).tolist()
        direction = 1.0 if u[0] < 0.5 else -1.0
        experts.append(
            CartpoleSwingupExpert(
                direction=direction,
                pump_strength=0.35 + 0.25 * u[1],
                position=0.3 * direction * u[2],
                std=std,
                name=f"random-{i}",
            )
        )
    return experts
