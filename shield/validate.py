"""Strict input validation for callers that want typed errors (the shield's main call never raises)."""

from __future__ import annotations

import numpy as np

from .config import ShieldConfig
from .types import AgentPredictions, CandidateTrajectory, EgoSpec, TrafficLights


class ShieldInputError(ValueError):
    """Base class: a shield input is malformed; the message names the field and the offending value."""


class InvalidEgoError(ShieldInputError):
    pass


class InvalidProposalError(ShieldInputError):
    pass


class InvalidAgentsError(ShieldInputError):
    pass


class InvalidLightsError(ShieldInputError):
    pass


def _arr(x, name, err):
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise err(f"{name} must be numeric, got {type(x).__name__}") from None


def validate_ego(ego: EgoSpec) -> None:
    p = _arr(ego.pose, "ego.pose", InvalidEgoError)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise InvalidEgoError(f"ego.pose must be 3 finite numbers, got {p!r}")
    for name in ("speed", "acceleration", "length", "width", "wheelbase", "rear_axle_to_center"):
        v = getattr(ego, name)
        if not np.isfinite(float(v)):
            raise InvalidEgoError(f"ego.{name} must be finite, got {v!r}")
    for name in ("length", "width", "wheelbase"):
        if getattr(ego, name) <= 0:
            raise InvalidEgoError(f"ego.{name} must be > 0, got {getattr(ego, name)!r}")


def validate_proposal(proposal: CandidateTrajectory, cfg: ShieldConfig | None = None) -> None:
    from .rules.kinematics import structure_violations
    cfg = cfg or ShieldConfig()
    bad = structure_violations(proposal.times, proposal.poses, cfg.pose_counts, cfg.max_horizon)
    if bad:
        p = np.asarray(proposal.poses, dtype=object)
        raise InvalidProposalError(f"proposal invalid: {bad[0].detail} (value {bad[0].value}, poses shape "
                                   f"{p.shape})")


def validate_agents(agents: AgentPredictions) -> None:
    ids = np.asarray(agents.ids)
    n = ids.shape[0] if ids.ndim else -1
    sizes = _arr(agents.sizes, "agents.sizes", InvalidAgentsError)
    boxes = _arr(agents.boxes, "agents.boxes", InvalidAgentsError)
    times = _arr(agents.times, "agents.times", InvalidAgentsError)
    if ids.ndim != 1 or np.asarray(agents.types).shape != (n,):
        raise InvalidAgentsError(f"agents.ids and agents.types must be (N,), got {ids.shape} and "
                                 f"{np.asarray(agents.types).shape}")
    if sizes.shape != (n, 2):
        raise InvalidAgentsError(f"agents.sizes must be ({n}, 2), got {sizes.shape}")
    if (sizes < 0).any() or not np.isfinite(sizes).all():
        i = int(np.argmax((sizes < 0).any(1) | ~np.isfinite(sizes).all(1)))
        raise InvalidAgentsError(f"agents.sizes[{i}] (agent {ids[i]}) must be finite and >= 0, got {sizes[i]}")
    if times.ndim != 1 or boxes.shape != (n, times.size, 3):
        raise InvalidAgentsError(f"agents.boxes must be ({n}, {times.size}, 3), got {boxes.shape}")
    if times.size > 1 and (np.diff(times) <= 0).any():
        raise InvalidAgentsError("agents.times must be strictly increasing")
    if agents.valid is not None and np.asarray(agents.valid).shape != (n, times.size):
        raise InvalidAgentsError(f"agents.valid must be ({n}, {times.size}), got {np.asarray(agents.valid).shape}")


def validate_lights(lights: TrafficLights) -> None:
    sl = _arr(lights.stop_lines, "lights.stop_lines", InvalidLightsError)
    m = sl.shape[0] if sl.ndim == 3 else -1
    if sl.ndim != 3 or sl.shape[1:] != (2, 2) or not np.isfinite(sl).all():
        raise InvalidLightsError(f"lights.stop_lines must be finite (M, 2, 2), got shape {sl.shape}")
    st = np.asarray(lights.states)
    if st.shape != (m, np.asarray(lights.times).size):
        raise InvalidLightsError(f"lights.states must be ({m}, H={np.asarray(lights.times).size}), got {st.shape}")
    if st.size and (st.min() < 0 or st.max() > 3):
        raise InvalidLightsError(f"lights.states must be LightState values 0..3, got range {st.min()}..{st.max()}")


def validate_inputs(ego, proposal, agents=None, lights=None, cfg=None) -> None:
    """Raise the first ShieldInputError found."""
    validate_ego(ego)
    validate_proposal(proposal, cfg)
    if agents is not None:
        validate_agents(agents)
    if lights is not None:
        validate_lights(lights)
