"""Balancing style experts for the reference Inverted Pendulum (``make_env("InvertedPendulum")``).

Observation ``[cart x, pole angle, cart velocity, pole angular velocity]`` (qpos ‖ qvel of
gymnasium's ``inverted_pendulum.xml``), action = cart force command in ``[-3, 3]`` (gear 100),
0.04 s per step. Sign conventions, checked on the model: a positive angle tilts the pole towards
``+x``; a positive action pushes the cart towards ``+x`` and tips the pole towards ``-x``.

The controller is linear state feedback around a moving set-point::

    x_ref = x0 + A * tanh(x_dot / v0)
    u     = -K · [x - x_ref, angle, x_dot, angle_dot]

``K`` is a discrete-time LQR gain of the model linearised at upright (frame skip 2). With
``A = 0`` the cart rests at ``x0``; with ``A > 0`` the set-point runs ahead of the cart in the
direction it moves, which destabilises the slow cart mode into a limit cycle: the cart sways
between about ``x0 - A`` and ``x0 + A`` (period about 6 s) while the pole stays balanced. The
policy is Markov: the "phase" of the sway is read from the cart velocity.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from flair_envs.experts.actor import ScriptedExpert

__all__ = ["IP_GAINS", "IP_STYLES", "InvertedPendulumExpert", "inverted_pendulum_styles"]

#: LQR gains ``K`` (``u = -K s``, ``s = [x - x_ref, angle, x_dot, angle_dot]``) of the model
#: linearised at upright with frame skip 2. ``"stiff"``: ``Q = diag(1, 10, 0.1, 0.1)``, ``R = 1``;
#: ``"tight"``: ``Q = diag(10, 10, 1, 1)``, ``R = 1`` (holds position harder, sways less).
IP_GAINS: dict[str, tuple[float, float, float, float]] = {
    "stiff": (-0.722, -6.83, -0.923, -1.084),
    "tight": (-1.812, -9.936, -1.864, -1.756),
}

#: The fixed table behind :func:`inverted_pendulum_styles`: ``name -> (x0, A, v0, gains)``.
IP_STYLES: dict[str, tuple[float, float, float, str]] = {
    "centre": (0.0, 0.0, 0.1, "stiff"),
    "right": (0.45, 0.0, 0.1, "stiff"),
    "left": (-0.45, 0.0, 0.1, "stiff"),
    "sway": (0.0, 0.3, 0.1, "stiff"),
    "wide-sway": (0.0, 0.55, 0.1, "stiff"),
    "right-sway": (0.35, 0.25, 0.1, "stiff"),
    "left-sway": (-0.35, 0.25, 0.1, "stiff"),
    "near-right-tight": (0.2, 0.0, 0.1, "tight"),
    "near-left-tight": (-0.2, 0.0, 0.1, "tight"),
    "left-of-centre-sway": (-0.15, 0.4, 0.1, "stiff"),
}


class InvertedPendulumExpert(ScriptedExpert):
    """A balancing controller with a cart set-point and an optional sway (limit cycle).

    Args:
        x0: cart set-point (the rail is ``[-1, 1]``; keep ``|x0| + sway_amplitude <= 0.6``).
        sway_amplitude: ``A``, half-width of the sway; ``0`` gives a still cart.
        sway_velocity: ``v0``, the cart speed at which the set-point has moved most of the way
            to ``x0 ± A`` (smaller = sharper switching).
        gains: a key of :data:`IP_GAINS` or four LQR gains ``K``.
        std: exploration std; ``None`` gives ``0.3`` (0.1 × the half-range 3).
        name: style name.

    Examples:
        >>> import torch
        >>> from torchrl_flair.envs import make_env
        >>> from flair_envs.experts import InvertedPendulumExpert
        >>> expert = InvertedPendulumExpert(x0=0.3, sway_amplitude=0.2)
        >>> env = make_env("InvertedPendulum", seed=0)
        >>> td = env.reset()
        >>> angles = []
        >>> for _ in range(1000):
        ...     td["action"] = expert(td["observation"])[0]
        ...     td = env.step(td)["next"]
        ...     angles.append(float(td["observation"][1].abs()))
        >>> max(angles) < 0.1
        True
    """

    env_name = "InvertedPendulum"
    observation_dim = 4
    action_dim = 1
    style_keys = ("x0", "sway_amplitude", "sway_velocity", "gains")

    x0: Tensor
    sway_amplitude: Tensor
    sway_velocity: Tensor
    gains: Tensor

    def __init__(
        self,
        *,
        x0: float = 0.0,
        sway_amplitude: float = 0.0,
        sway_velocity: float = 0.1,
        gains: str | Sequence[float] | Tensor = "stiff",
        std: float | None = None,
        name: str = "",
    ) -> None:
        super().__init__(action_low=-3.0, action_high=3.0, std=std, name=name)
        if sway_velocity <= 0:
            raise ValueError(f"sway_velocity must be positive, got {sway_velocity}")
        if sway_amplitude < 0:
            raise ValueError(f"sway_amplitude must be >= 0, got {sway_amplitude}")
        if isinstance(gains, str):
            if gains not in IP_GAINS:
                raise ValueError(f"unknown gains {gains!r}; known: {sorted(IP_GAINS)}")
            gains = IP_GAINS[gains]
        k = torch.as_tensor(gains, dtype=torch.float32).reshape(-1)
        if k.shape != (4,):
            raise ValueError(f"gains must have 4 entries, got shape {tuple(k.shape)}")
        self._register_style(
            x0=x0, sway_amplitude=sway_amplitude, sway_velocity=sway_velocity, gains=k
        )

    def mean(self, observation: Tensor) -> Tensor:
        """Cart force ``-K · [x - x_ref, angle, x_dot, angle_dot]`` (``[..., 1]``)."""
        x, angle, x_dot, angle_dot = observation.unbind(-1)
        x_ref = self.x0 + self.sway_amplitude * torch.tanh(x_dot / self.sway_velocity)
        state = torch.stack([x - x_ref, angle, x_dot, angle_dot], dim=-1)
        return -(state * self.gains).sum(-1, keepdim=True)


def inverted_pendulum_styles(
    n: int = 10, seed: int = 0, *, std: float | None = None
) -> list[InvertedPendulumExpert]:
    """``n`` distinct Inverted Pendulum styles.

    The first ``min(n, 10)`` are the fixed table :data:`IP_STYLES` (``seed`` does not change
    them). Styles beyond 10 are drawn from ``seed``: ``x0 ~ U(-0.4, 0.4)``, ``A ~ U(0, 0.6 -
    |x0|)``, ``v0 ~ U(0.05, 0.3)``, gains ``"stiff"``.

    Args:
        n: number of styles.
        seed: seed of the extra draws.
        std: exploration std of every expert (``None``: 0.3).

    Returns:
        A list of :class:`InvertedPendulumExpert`.

    Examples:
        >>> from flair_envs.experts import inverted_pendulum_styles
        >>> experts = inverted_pendulum_styles()
        >>> len(experts), experts[1].name, round(experts[1].style()["x0"], 3)
        (10, 'right', 0.45)
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    experts = [
        InvertedPendulumExpert(
            x0=x0, sway_amplitude=a, sway_velocity=v0, gains=g, std=std, name=name
        )
        for name, (x0, a, v0, g) in list(IP_STYLES.items())[:n]
    ]
    gen = torch.Generator().manual_seed(int(seed))
    for i in range(len(experts), n):
        u = torch.rand(3, generator=gen).tolist()
        x0 = 0.8 * u[0] - 0.4
        experts.append(
            InvertedPendulumExpert(
                x0=x0,
                sway_amplitude=u[1] * (0.6 - abs(x0)),
                sway_velocity=0.05 + 0.25 * u[2],
                std=std,
                name=f"random-{i}",
            )
        )
    return experts
