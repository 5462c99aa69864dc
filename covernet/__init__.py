"""covernet: the coverage neural network of Rastgoftar's "Deep and Decentralized Multi-Agent
Coverage of a Target with Unknown Distribution", as read in DESIGN.md.

Pure numpy, scipy and osqp: importing it loads neither zenoh nor pymavlink, and the in-flight
law loads neither scipy nor osqp (the functions that need them import them).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from covernet.errors import CovernetError, GainError, GeometryError, TargetError
    from covernet.gains import Gains, discretize, gains_from_poles
    from covernet.law import FleetLaw, FollowerLaw
    from covernet.network import Network, build_network
    from covernet.planning import Plan, plan
    from covernet.simulate import Flight, simulate
    from covernet.targets import Targets, builtin, load_csv

#: Where each name of the package's face lives; loaded on first use (PEP 562), so that a bridge,
#: which needs the law and the geometry, never loads the planner and the dry run.
_HOMES = {
    "CovernetError": "covernet.errors",
    "GainError": "covernet.errors",
    "GeometryError": "covernet.errors",
    "TargetError": "covernet.errors",
    "Gains": "covernet.gains",
    "discretize": "covernet.gains",
    "gains_from_poles": "covernet.gains",
    "FleetLaw": "covernet.law",
    "FollowerLaw": "covernet.law",
    "Network": "covernet.network",
    "build_network": "covernet.network",
    "Plan": "covernet.planning",
    "plan": "covernet.planning",
    "Flight": "covernet.simulate",
    "simulate": "covernet.simulate",
    "Targets": "covernet.targets",
    "builtin": "covernet.targets",
    "load_csv": "covernet.targets",
}


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'covernet' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "CovernetError",
    "FleetLaw",
    "Flight",
    "FollowerLaw",
    "GainError",
    "Gains",
    "GeometryError",
    "Network",
    "Plan",
    "TargetError",
    "Targets",
    "build_network",
    "builtin",
    "discretize",
    "gains_from_poles",
    "load_csv",
    "plan",
    "simulate",
]
