"""Heuristic landing style experts for ``make_env("LunarLanderContinuous")``.

Observation (gymnasium ``LunarLanderContinuous-v3``): ``[x, y, vx, vy, angle, angular velocity,
left leg contact, right leg contact]`` in the env's normalised units (``x = ±1`` is the edge of
the screen, the pad is ``|x| < 0.2`` at ``y = 0``); action ``[main, lateral]`` in ``[-1, 1]``.

The controller keeps gymnasium's ``heuristic`` inner loops (attitude from the side engines, a
proportional vertical-speed loop on the main engine, "just slow the fall" once a leg touches)
and replaces its outer loop by a styled glide path:

* the lateral reference ``x_ref(y) = x_land + x_approach * clamp((y - y_final) / (y_approach -
  y_final), 0, 1)``: above ``y_approach`` the lander heads for ``x_land + x_approach``, then
  glides diagonally to ``x_land`` and makes a vertical final descent below ``y_final``;
* the desired lateral speed ``clamp(-lateral_gain * (x - x_ref), ±lateral_speed)`` sets the
  attitude target (``clamp(vx - vx_des, ±0.4)`` rad, as in the heuristic);
* the desired vertical speed is ``-min(descent_speed, 0.5 y + 0.1)`` times
  ``exp(-((x - x_ref) / align_tolerance)²)``: the lander holds its altitude while it is off the
  path and descends (slower near the ground) once on it.

Everything is a smooth function or a ``clamp``/``where`` of the observation, so the policy is
Markov and ``vmap``-able.
"""

from __future__ import annotations

import torch
from torch import Tensor

from flair_envs.experts.actor import ScriptedExpert

__all__ = ["LL_STYLES", "LunarLanderExpert", "lunar_lander_styles"]

_ANGLE_LIMIT = 0.4  # rad, the heuristic's attitude limit
_ANGLE_GAIN, _ANGULAR_DAMPING = 0.5, 1.0  # heuristic's attitude loop
_VY_GAIN = 0.5  # heuristic's vertical-speed loop
_ENGINE_GAIN = 20.0  # heuristic's output scaling
_GLIDE_GAIN, _TOUCHDOWN_SPEED = 0.5, 0.1  # descent speed near the ground: 0.5 y + 0.1

#: The fixed table behind :func:`lunar_lander_styles`: ``name -> keyword arguments``.
LL_STYLES: dict[str, dict[str, float]] = {
    "straight": {},
    "land-right": {"x_land": 0.08},
    "land-left": {"x_land": -0.08},
    "approach-right": {"x_approach": 0.4},
    "approach-left": {"x_approach": -0.4},
    "slow-descent": {"descent_speed": 0.25},
    "fast-descent": {"descent_speed": 1.0, "lateral_gain": 1.5},
    "high-glide-right": {"x_approach": 0.3, "y_approach": 1.2},
    "low-pass-left": {"x_approach": -0.3, "y_approach": 0.5, "y_final": 0.2},
    "wide-right-land-left": {"x_land": -0.06, "x_approach": 0.5, "lateral_speed": 0.4},
}


class LunarLanderExpert(ScriptedExpert):
    """A styled version of gymnasium's Lunar Lander heuristic.

    Args:
        x_land: landing spot (keep ``|x_land| <= 0.1``: the lander's legs must stay on the pad).
        x_approach: lateral offset of the approach point from ``x_land``.
        y_approach: altitude of the approach point (start of the diagonal glide).
        y_final: altitude below which the descent is vertical over ``x_land``.
        descent_speed: cap on the descent speed (normalised units; the heuristic has none).
        lateral_gain: desired lateral speed per unit of lateral error.
        lateral_speed: cap on the desired lateral speed.
        align_tolerance: lateral error at which the descent rate has fallen to ``1/e``.
        std: exploration std; ``None`` gives ``0.1``.
        name: style name.

    Examples:
        >>> import torch
        >>> from torchrl_flair.envs import make_env
        >>> from flair_envs.experts import LunarLanderExpert, expert_actor
        >>> env = make_env("LunarLanderContinuous", seed=0)
        >>> actor = expert_actor(LunarLanderExpert(x_approach=0.4), deterministic_by_default=True)
        >>> td = env.rollout(500, actor)  # stops at termination (standard protocol)
        >>> bool(td["next", "reward"].sum() > 100), bool(td["next", "terminated"][-1])
        (True, True)
    """

    env_name = "LunarLanderContinuous"
    observation_dim = 8
    action_dim = 2
    style_keys = (
        "x_land",
        "x_approach",
        "y_approach",
        "y_final",
        "descent_speed",
        "lateral_gain",
        "lateral_speed",
        "align_tolerance",
    )

    x_land: Tensor
    x_approach: Tensor
    y_approach: Tensor
    y_final: Tensor
    descent_speed: Tensor
    lateral_gain: Tensor
    lateral_speed: Tensor
    align_tolerance: Tensor

    def __init__(
        self,
        *,
        x_land: float = 0.0,
        x_approach: float = 0.0,
        y_approach: float = 0.8,
        y_final: float = 0.3,
        descent_speed: float = 0.5,
        lateral_gain: float = 1.0,
        lateral_speed: float = 0.6,
        align_tolerance: float = 0.1,
        std: float | None = None,
        name: str = "",
    ) -> None:
        super().__init__(action_low=-1.0, action_high=1.0, std=std, name=name)
        if y_approach <= y_final:
            raise ValueError(f"y_approach ({y_approach}) must be above y_final ({y_final})")
        for key, value in (
            ("descent_speed", descent_speed),
            ("lateral_gain", lateral_gain),
            ("lateral_speed", lateral_speed),
            ("align_tolerance", align_tolerance),
        ):
            if value <= 0:
                raise ValueError(f"{key} must be positive, got {value}")
        self._register_style(
            x_land=x_land,
            x_approach=x_approach,
            y_approach=y_approach,
            y_final=y_final,
            descent_speed=descent_speed,
            lateral_gain=lateral_gain,
            lateral_speed=lateral_speed,
            align_tolerance=align_tolerance,
        )

    def mean(self, observation: Tensor) -> Tensor:
        """Engine commands ``[main, lateral]`` (``[..., 2]``)."""
        x, y, vx, vy, angle, angular_vel, leg_l, leg_r = observation.unbind(-1)
        glide = ((y - self.y_final) / (self.y_approach - self.y_final)).clamp(0.0, 1.0)
        dx = x - (self.x_land + self.x_approach * glide)
        vx_des = torch.maximum(
            torch.minimum(-self.lateral_gain * dx, self.lateral_speed), -self.lateral_speed
        )
        angle_target = (vx - vx_des).clamp(-_ANGLE_LIMIT, _ANGLE_LIMIT)
        on_path = torch.exp(-((dx / self.align_tolerance) ** 2))
        sink = torch.minimum(self.descent_speed, _GLIDE_GAIN * y.clamp(min=0.0) + _TOUCHDOWN_SPEED)
        angle_todo = (angle_target - angle) * _ANGLE_GAIN - angular_vel * _ANGULAR_DAMPING
        hover_todo = (-on_path * sink - vy) * _VY_GAIN
        contact = (leg_l + leg_r) > 0.5
        angle_todo = torch.where(contact, torch.zeros_like(angle_todo), angle_todo)
        hover_todo = torch.where(contact, -_VY_GAIN * vy, hover_todo)
        return torch.stack([hover_todo * _ENGINE_GAIN - 1.0, -angle_todo * _ENGINE_GAIN], -1)


def lunar_lander_styles(
    n: int = 10, seed: int = 0, *, std: float | None = None
) -> list[LunarLanderExpert]:
    """``n`` distinct Lunar Lander styles.

    The first ``min(n, 10)`` are the fixed table :data:`LL_STYLES` (``seed`` does not change
    them). Styles beyond 10 are drawn from ``seed``: ``x_land ~ U(-0.06, 0.06)``,
    ``x_approach ~ U(-0.45, 0.45)``, ``y_approach ~ U(0.5, 1.2)``, ``descent_speed ~ U(0.25,
    1.0)``, the rest at their defaults.

    Args:
        n: number of styles.
        seed: seed of the extra draws.
        std: exploration std of every expert (``None``: 0.1).

    Returns:
        A list of :class:`LunarLanderExpert`.

    Examples:
        >>> from flair_envs.experts import lunar_lander_styles
        >>> [e.name for e in lunar_lander_styles(3)]
        ['straight', 'land-right', 'land-left']
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    experts = [
        LunarLanderExpert(**kwargs, std=std, name=name)
        for name, kwargs in list(LL_STYLES.items())[:n]
    ]
    gen = torch.Generator().manual_seed(int(seed))
    for i in range(len(experts), n):
        u = torch.rand(4, generator=gen).tolist()
        experts.append(
            LunarLanderExpert(
                x_land=0.12 * u[0] - 0.06,
                x_approach=0.9 * u[1] - 0.45,
                y_approach=0.5 + 0.7 * u[2],
                descent_speed=0.25 + 0.75 * u[3],
                std=std,
                name=f"random-{i}",
            )
        )
    return experts
