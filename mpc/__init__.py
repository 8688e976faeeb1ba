"""MPC smoother: from a proposed trajectory to a dynamically feasible plan (DESIGN §6).

Imports only numpy, scipy, casadi, osqp and the project's core (align2act.core: its numba loops included).
"""
from .comfort import comfort_check
from .config import MPCConfig, VehicleParameters
from .model import rollout
from .osqp_smoother import OsqpSmoother
from .types import InitialState, MPCResult, Reference


def make_smoother(config: MPCConfig | None = None):
    """The smoother for `config.backend`: OsqpSmoother ("osqp") or CasadiSmoother ("ipopt" | "fatrop")."""
    config = config or MPCConfig()
    if config.backend == "osqp":
        return OsqpSmoother(config)
    from .casadi_smoother import CasadiSmoother

    return CasadiSmoother(config)


def __getattr__(name):
    if name == "CasadiSmoother":  # lazy: building CasADi functions is not free
        from .casadi_smoother import CasadiSmoother

        return CasadiSmoother
    raise AttributeError(name)


__all__ = ["VehicleParameters", "MPCConfig", "InitialState", "Reference", "MPCResult", "make_smoother",
           "OsqpSmoother", "CasadiSmoother", "rollout", "comfort_check"]
