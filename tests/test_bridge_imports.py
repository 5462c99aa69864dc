"""A bridge on a companion computer flies without scipy, osqp or matplotlib: its process loads
the fleet file's links, takes its mission and decides, and none of them is imported."""

from __future__ import annotations

import json
import subprocess
import sys

from support import REPO

CHILD = """
import json, sys
import numpy as np
import agent_bridge.cli
from agent_bridge.policy import BridgePolicy
from fleet.codecs import Mission
from fleet.fleetfile import load

fleet = load(sys.argv[1], spawns=False)
policy = BridgePolicy(21)
policy.set_mission(Mission.decode(open(sys.argv[2], "rb").read()))
law = policy.law
triangle = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [0.0, 10.0, 10.0]])
rng = np.random.default_rng(1)
points = rng.uniform(0.5, 4.0, (40, 2))
decision = law.decide(triangle, points, np.ones(len(points)))
heavy = sorted({m.split(".")[0] for m in sys.modules} & {"scipy", "osqp", "matplotlib"})
print(json.dumps({"heavy": heavy, "weights": np.asarray(decision.weights).tolist(), "solver": law.solver}))
"""


def test_a_bridge_takes_its_mission_and_decides_without_scipy(tmp_path) -> None:
    from fleet.fleetfile import load
    from gcs.mission import mission_for

    fleet_path = REPO / "deploy" / "fleet.toml"
    (tmp_path / "mission.bin").write_bytes(mission_for(load(fleet_path), 1, "coverage").encode())
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(fleet_path), str(tmp_path / "mission.bin")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["solver"] == "closed"
    assert doc["heavy"] == [], doc
    assert abs(sum(doc["weights"]) - 1.0) < 1e-9 and min(doc["weights"]) >= 1e-3 - 1e-12
