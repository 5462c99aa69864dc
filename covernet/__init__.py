"""covernet: the coverage neural network of Rastgoftar's "Deep and Decentralized Multi-Agent
Coverage of a Target with Unknown Distribution", as read in DESIGN.md.

Pure numpy, scipy and osqp: importing it loads neither zenoh nor pymavlink, and the in-flight
law loads neither scipy nor osqp (the functions that need them import them).
"""

from covernet.errors import CovernetError, GainError, GeometryError, TargetError
from covernet.gains import Gains, discretize, gains_from_poles
from covernet.law import FleetLaw, FollowerLaw
from covernet.network import Network, build_network
from covernet.planning import Plan, plan
from covernet.simulate import Flight, simulate
from covernet.targets import Targets, builtin, load_csv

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
