"""Path-following landing style experts for ``make_env("LunarLanderContinuous")``.

Observation (gymnasium ``LunarLanderContinuous-v3``): ``[x, y, vx, vy, angle, angular velocity,
left leg contact, right leg contact]`` in the env's normalised units (``x = ±1`` is the edge of
the screen, the pad is ``|x| < 0.2`` at ``y = 0``, the lander starts at ``(0, 1.4)``); action
``[main, lateral]`` in ``[-1, 1]``. Per step, ``x`` moves by ``0.01 vx`` and ``y`` by
``0.0225 vy``.

A style is a flight path made of three glides and a vertical final descent,

* the **out** leg from the start ``(0, 1.4)`` to the turn point ``(x_turn, y_turn)``,
* the **cross** leg from the turn point to the cross point ``(x_cross, y_cross)``,
* the **approach** leg from the cross point to ``(x_land, y_final)``, a quadratic ease-in that
  arrives over the landing spot with no lateral speed,
* the vertical **final** descent onto ``x_land``,

each glide with its own descent speed (``sink_out``, ``sink_cross``, ``sink_approach``). The
lateral reference ``x_ref(y)`` is a function of the altitude only, so the policy is Markov:

* ``x_ref`` and its slope are read at a look-ahead altitude (the altitude 10 steps ahead at the
  current sink rate), so the lander starts its turns early instead of overshooting them;
* the desired lateral speed is the path's feed-forward ``2.25 · slope · vy_des`` plus a capped,
  braking-limited ``-min(2|e|, sqrt(2|e|), 0.8) sign(e)`` on the lateral error ``e = x - x_ref``;
* the desired vertical speed is ``-sink · exp(-(e / 0.3)²)`` (hold the altitude while far off
  the path), with ``sink`` capped by ``0.5 y + 0.12`` near the ground;
* an attitude target ``clamp(2 (vx - vx_des), ±0.6)`` rad is flown by a stiff attitude loop on
  the side engines, and the main engine tracks the vertical speed around the hover thrust
  (with a ``1 / cos(angle)`` tilt compensation);
* once a leg touches, the side engines stop and the main engine only slows the fall (as in
  gymnasium's ``heuristic``).

Why paths rather than gymnasium's heuristic: the env starts every episode with a random push of
up to ±0.8 in ``vx`` and ±0.55 in ``vy``. The tight, feed-forward path tracking rejects it in
about 50 steps, after which the trajectories of one style fly the same path (the within-style
k-NN KL is small), while the ten table styles fly ten different paths to landing spots spread
over ``x = -0.09 ... +0.08`` (the between-style KL is large). The table (:data:`LL_STYLES`) was
picked from 270 random path styles (the generator of :func:`lunar_lander_styles` beyond 10) for
the separability of their reference-protocol rollouts (env seeds 0 and 1); see
``docs/datasets.md``. Every table style lands and rests on the pad: 1599 of 1600 sampled
standard-protocol episodes (return >= 131); in one, right-hook overshot its turn after a strong
upward push and left the screen.

Everything is a smooth function or a ``clamp``/``where`` of the observation, so the policy is
Markov and ``vmap``-able.
"""

from __future__ import annotations

import torch
from torch import Tensor

from flair_envs.experts.actor import ScriptedExpert

__all__ = ["LL_STYLES", "LunarLanderExpert", "lunar_lander_styles"]

_Y_START = 1.4  # altitude of the start (the out leg begins at (0, _Y_START))
_DY_PER_VY = 0.0225  # y moves by 0.0225 vy per step ...
_DX_PER_VX = 0.01  # ... and x by 0.01 vx


def _f32(value: float) -> Tensor:
    return torch.tensor(value, dtype=torch.float32)


# Controller constants, float32 0-dim tensors (the arithmetic below is float32 throughout).
_LEAD = _f32(10.0)  # look-ahead (steps) of the path reference
_APPROACH_SHAPE = _f32(2.0)  # x_ref on the approach leg: x_land + (x_cross - x_land) u^2
_ALIGN_TOLERANCE = _f32(0.3)  # lateral error at which the descent rate has fallen to 1/e
_LATERAL_GAIN = _f32(2.0)  # lateral speed per unit of lateral error ...
_LATERAL_SPEED = _f32(0.8)  # ... capped ...
_BRAKE = _f32(1.0)  # ... and braking-limited: sqrt(2 _BRAKE |e|)
_FEED_FORWARD = _f32(1.0)  # weight of the path's lateral-speed feed-forward
_VX_GAIN = _f32(2.0)  # attitude target per unit of lateral speed error ...
_ANGLE_LIMIT = _f32(0.6)  # ... capped (rad)
_ANGLE_GAIN, _ANGULAR_DAMPING = _f32(3.0), _f32(1.5)  # attitude loop (side engines)
_HOVER, _TILT_COMP = _f32(0.11), _f32(1.0)  # main engine hover command, 1/cos(angle) boost
_VY_GAIN = _f32(10.0)  # main engine: vertical speed loop
_GLIDE_GAIN, _TOUCHDOWN_SPEED = _f32(0.5), _f32(0.12)  # descent cap near the ground: 0.5 y + 0.12
_FINAL_SINK = _f32(0.5)  # descent speed cap on the final leg (the ground cap binds first)
_CONTACT_VY_GAIN = _f32(10.0)  # once a leg touches: main = -1 - 10 vy (slow the fall)
_ENGINE_GAIN = 20.0  # output scaling (gymnasium's heuristic)

_TABLE_KEYS = (
    "x_turn",
    "y_turn",
    "x_cross",
    "y_cross",
    "x_land",
    "sink_out",
    "sink_cross",
    "sink_approach",
)
# fmt: off
_TABLE = (  # name, then _TABLE_KEYS
    ("wide-left",  -0.582,  0.919, -0.135,  0.655, -0.047,  0.204,  0.152,  0.285),
    ("left-dive",  -0.392,  1.072,  0.037,  0.346, -0.080,  0.127,  0.465,  0.138),
    ("wide-right",  0.559,  0.907, -0.060,  0.385,  0.003,  0.253,  0.188,  0.256),
    ("zigzag",     -0.274,  0.970,  0.181,  0.631,  0.018,  0.380,  0.200,  0.199),
    ("right-dive",  0.511,  0.985,  0.182,  0.445,  0.082,  0.163,  0.418,  0.112),
    ("left-short", -0.258,  0.930, -0.121,  0.697, -0.016,  0.133,  0.319,  0.293),
    ("right-high",  0.162,  1.105,  0.122,  0.669, -0.065,  0.149,  0.485,  0.235),
    ("right-hook",  0.210,  1.006, -0.047,  0.732, -0.001,  0.496,  0.120,  0.245),
    ("left-low",   -0.356,  0.765,  0.004,  0.325,  0.083,  0.356,  0.148,  0.128),
    ("left-high",  -0.241,  1.188,  0.031,  0.754,  0.037,  0.188,  0.131,  0.392),
)
# fmt: on
#: The fixed table behind :func:`lunar_lander_styles`: ``name -> keyword arguments``.
LL_STYLES: dict[str, dict[str, float]] = {
    name: dict(zip(_TABLE_KEYS, values, strict=True)) for name, *values in _TABLE
}


def _leg(y: Tensor, y_hi: Tensor, y_lo: Tensor, x_hi: Tensor, x_lo: Tensor, power=None):
    """``x`` on the leg from ``(x_hi, y_hi)`` down to ``(x_lo, y_lo)`` and ``dx/dy`` there."""
    u = ((y - y_lo) / (y_hi - y_lo)).clamp(0, 1)
    if power is None:
        return x_lo + (x_hi - x_lo) * u, (x_hi - x_lo) / (y_hi - y_lo)
    return (
        x_lo + (x_hi - x_lo) * u**power,
        (x_hi - x_lo) / (y_hi - y_lo) * power * u ** (power - 1),
    )


class LunarLanderExpert(ScriptedExpert):
    """A path-following Lunar Lander style: three glides through two waypoints, then down.

    Args:
        x_turn: lateral position of the turn point (end of the out leg).
        y_turn: altitude of the turn point (below the start altitude 1.4).
        x_cross: lateral position of the cross point (end of the cross leg).
        y_cross: altitude of the cross point (below ``y_turn``).
        x_land: landing spot (keep ``|x_land| <= 0.12``: both legs must stay on the pad).
        y_final: altitude below which the descent is vertical over ``x_land`` (below
            ``y_cross``).
        sink_out: descent speed on the out leg (normalised ``vy`` units).
        sink_cross: descent speed on the cross leg.
        sink_approach: descent speed on the approach leg.
        std: exploration std; ``None`` gives ``0.1``.
        name: style name.

    Raises:
        ValueError: for waypoints that are not strictly descending (``1.4 > y_turn > y_cross >
            y_final > 0``), a waypoint outside ``|x| < 0.9``, a landing spot off the pad
            (``|x_land| > 0.15``) or a non-positive descent speed.

    Examples:
        >>> import torch
        >>> from torchrl_flair.envs import make_env
        >>> from flair_envs.experts import LunarLanderExpert, expert_actor
        >>> env = make_env("LunarLanderContinuous", seed=0)
        >>> actor = expert_actor(LunarLanderExpert(x_turn=0.4), deterministic_by_default=True)
        >>> td = env.rollout(500, actor)  # stops at termination (standard protocol)
        >>> bool(td["next", "reward"].sum() > 100), bool(td["next", "terminated"][-1])
        (True, True)
    """

    env_name = "LunarLanderContinuous"
    observation_dim = 8
    action_dim = 2
    style_keys = (
        "x_turn",
        "y_turn",
        "x_cross",
        "y_cross",
        "x_land",
        "y_final",
        "sink_out",
        "sink_cross",
        "sink_approach",
    )

    x_turn: Tensor
    y_turn: Tensor
    x_cross: Tensor
    y_cross: Tensor
    x_land: Tensor
    y_final: Tensor
    sink_out: Tensor
    sink_cross: Tensor
    sink_approach: Tensor

    def __init__(
        self,
        *,
        x_turn: float = 0.3,
        y_turn: float = 1.0,
        x_cross: float = 0.0,
        y_cross: float = 0.6,
        x_land: float = 0.0,
        y_final: float = 0.2,
        sink_out: float = 0.3,
        sink_cross: float = 0.3,
        sink_approach: float = 0.2,
        std: float | None = None,
        name: str = "",
    ) -> None:
        super().__init__(action_low=-1.0, action_high=1.0, std=std, name=name)
        if not _Y_START > y_turn > y_cross > y_final > 0.0:
            raise ValueError(
                f"waypoints must descend: {_Y_START} > y_turn ({y_turn}) > y_cross ({y_cross}) "
                f"> y_final ({y_final}) > 0"
            )
        for key, value in (("x_turn", x_turn), ("x_cross", x_cross)):
            if abs(value) >= 0.9:
                raise ValueError(f"{key} must be inside |x| < 0.9, got {value}")
        if abs(x_land) > 0.15:
            raise ValueError(f"x_land must be on the pad (|x_land| <= 0.15), got {x_land}")
        for key, value in (
            ("sink_out", sink_out),
            ("sink_cross", sink_cross),
            ("sink_approach", sink_approach),
        ):
            if value <= 0:
                raise ValueError(f"{key} must be positive, got {value}")
        self._register_style(
            x_turn=x_turn,
            y_turn=y_turn,
            x_cross=x_cross,
            y_cross=y_cross,
            x_land=x_land,
            y_final=y_final,
            sink_out=sink_out,
            sink_cross=sink_cross,
            sink_approach=sink_approach,
        )

    def path(self, y: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The style's path at altitude ``y``: ``(x_ref, dx_ref/dy, descent speed)``."""
        zero = torch.zeros_like(y)
        x_out, s_out = _leg(y, _f32(_Y_START), self.y_turn, zero, self.x_turn)
        x_cr, s_cr = _leg(y, self.y_turn, self.y_cross, self.x_turn, self.x_cross)
        x_ap, s_ap = _leg(y, self.y_cross, self.y_final, self.x_cross, self.x_land, _APPROACH_SHAPE)
        out = y >= self.y_turn
        cross = (y < self.y_turn) & (y >= self.y_cross)
        approach = (y < self.y_cross) & (y >= self.y_final)
        above = y > _Y_START
        x_ref = torch.where(
            out, x_out, torch.where(cross, x_cr, torch.where(approach, x_ap, self.x_land + zero))
        )
        slope = torch.where(
            out,
            torch.where(above, zero, s_out),
            torch.where(cross, s_cr, torch.where(approach, s_ap, zero)),
        )
        sink = torch.where(
            out,
            self.sink_out,
            torch.where(
                cross,
                self.sink_cross,
                torch.where(approach, self.sink_approach, _FINAL_SINK + zero),
            ),
        )
        return x_ref, slope, sink

    def mean(self, observation: Tensor) -> Tensor:
        """Engine commands ``[main, lateral]`` (``[..., 2]``)."""
        x, y, vx, vy, angle, angular_vel, leg_l, leg_r = observation.unbind(-1)
        y_ahead = y + _DY_PER_VY * _LEAD * vy.clamp(max=0.0)  # the altitude _LEAD steps ahead
        x_ref, slope, sink = self.path(y_ahead)
        sink = torch.minimum(sink, _GLIDE_GAIN * y.clamp(min=0.0) + _TOUCHDOWN_SPEED)
        err = x - x_ref
        on_path = torch.exp(-((err / _ALIGN_TOLERANCE) ** 2))
        vy_des = -on_path * sink
        correction = torch.minimum(
            torch.minimum(_LATERAL_GAIN * err.abs(), _LATERAL_SPEED),
            torch.sqrt(2 * _BRAKE * err.abs()),
        )
        ratio = _DY_PER_VY / _DX_PER_VX
        vx_des = -torch.sign(err) * correction + _FEED_FORWARD * ratio * slope * vy_des
        angle_target = torch.maximum(
            torch.minimum(_VX_GAIN * (vx - vx_des), _ANGLE_LIMIT), -_ANGLE_LIMIT
        )
        angle_todo = (angle_target - angle) * _ANGLE_GAIN - angular_vel * _ANGULAR_DAMPING
        tilt = 1.0 / torch.cos(angle.clamp(-1.0, 1.0)) - 1.0
        main = _HOVER + _TILT_COMP * (1.0 + _HOVER) * tilt + _VY_GAIN * (vy_des - vy)
        contact = (leg_l + leg_r) > 0.5
        angle_todo = torch.where(contact, torch.zeros_like(angle_todo), angle_todo)
        main = torch.where(contact, -1.0 - _CONTACT_VY_GAIN * vy, main)
        return torch.stack([main, -_ENGINE_GAIN * angle_todo], -1)


def _random_style(gen: torch.Generator) -> dict[str, float]:
    """One random valid style (rejection sampling; deterministic for ``gen``'s state)."""
    while True:
        u = torch.rand(9, generator=gen).tolist()
        x_turn = (0.15 + 0.55 * u[0]) * (1.0 if u[1] < 0.5 else -1.0)
        y_turn = 0.75 + 0.45 * u[2]
        x_cross = -0.7 + 1.4 * u[3]
        y_cross = 0.3 + (y_turn - 0.5) * u[4]
        x_land = -0.12 + 0.24 * u[5]
        sink_out, sink_cross, sink_approach = 0.1 + 0.4 * u[6], 0.1 + 0.4 * u[7], 0.1 + 0.3 * u[8]
        y_final = 0.2
        if abs(x_cross) > 0.4 and y_cross < 0.35:  # stay clear of the terrain beside the pad
            continue
        speeds = (
            abs(x_turn) / (_Y_START - y_turn) * sink_out,
            abs(x_cross - x_turn) / (y_turn - y_cross) * sink_cross,
            2.0 * abs(x_cross - x_land) / (y_cross - y_final) * sink_approach,  # peak: 2x mean
        )
        ratio = _DY_PER_VY / _DX_PER_VX
        if max(speeds[0], speeds[1]) * ratio > 0.65 or speeds[2] * ratio > 0.5:
            continue
        steps = (
            (_Y_START - y_turn) / sink_out
            + (y_turn - y_cross) / sink_cross
            + (y_cross - y_final) / sink_approach
        ) / _DY_PER_VY
        if not 210.0 <= steps <= 350.0:
            continue
        return {
            "x_turn": round(x_turn, 3),
            "y_turn": round(y_turn, 3),
            "x_cross": round(x_cross, 3),
            "y_cross": round(y_cross, 3),
            "x_land": round(x_land, 3),
            "sink_out": round(sink_out, 3),
            "sink_cross": round(sink_cross, 3),
            "sink_approach": round(sink_approach, 3),
        }


def lunar_lander_styles(
    n: int = 10, seed: int = 0, *, std: float | None = None
) -> list[LunarLanderExpert]:
    """``n`` distinct Lunar Lander styles.

    The first ``min(n, 10)`` are the fixed table :data:`LL_STYLES` (``seed`` does not change
    them). Styles beyond 10 are drawn from ``seed``: ``|x_turn| ~ U(0.15, 0.7)`` on a random
    side, ``y_turn ~ U(0.75, 1.2)``, ``x_cross ~ U(-0.7, 0.7)``, ``y_cross ~ U(0.3, y_turn -
    0.2)``, ``x_land ~ U(-0.12, 0.12)``, ``sink_out, sink_cross ~ U(0.1, 0.5)``, ``sink_approach
    ~ U(0.1, 0.4)``, redrawn until the legs' lateral speeds stay below 0.65 (0.5 on the
    approach), the cross point clears the terrain and the glides take 210-350 steps.

    Args:
        n: number of styles.
        seed: seed of the extra draws.
        std: exploration std of every expert (``None``: 0.1).

    Returns:
        A list of :class:`LunarLanderExpert`.

    Examples:
        >>> from flair_envs.experts import lunar_lander_styles
        >>> [e.name for e in lunar_lander_styles(3)]
        ['wide-left', 'left-dive', 'wide-right']
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    experts = [
        LunarLanderExpert(**kwargs, std=std, name=name)
        for name, kwargs in list(LL_STYLES.items())[:n]
    ]
    gen = torch.Generator().manual_seed(int(seed))
    for i in range(len(experts), n):
        experts.append(LunarLanderExpert(**_random_style(gen), std=std, name=f"random-{i}"))
    return experts
