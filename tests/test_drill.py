"""``gcs drill`` end to end on a small fleet: it brings the fleet up, kills a bridge and the
gcs, judges both recoveries, lands the fleet and stops every process it started."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from support import LIVE_FLIGHT, REPO, free_tcp_port, free_udp_base, write_fleet


@LIVE_FLIGHT
def test_the_drill_breaks_a_small_fleet_and_judges_each_recovery(tmp_path: Path) -> None:
    fleet = write_fleet(
        tmp_path / "fleet.toml", free_udp_base(9), layers=1, name="drill", router_port=free_tcp_port()
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "drill",
            "--fleet",
            str(fleet),
            "--faults",
            "bridge,gcs,vehicle",
            "--out",
            str(tmp_path / "logs"),
            "--json",
            str(tmp_path / "drill.json"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads((tmp_path / "drill.json").read_text())
    assert [f["fault"] for f in doc["faults"]] == ["bridge", "gcs", "vehicle"]
    for f in doc["faults"]:
        assert f["ok"] and f["recovered_s"] is not None, f
        assert f["log"]["readable"] and f["log"]["up_to_fault"], f
        assert f["min_altitude_m"] > 5.0 and f["min_separation_m"] > 1.0, f
    gcs = next(f for f in doc["faults"] if f["fault"] == "gcs")
    assert gcs["log"]["complete"] is False  # the killed gcs's log, read up to the kill
    assert doc["final_log"]["complete"] is True  # the last gcs landed the fleet and closed its log
    assert "fault     ok" in out.stderr


def test_an_unknown_fault_is_a_usage_error() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "gcs", "drill", "--faults", "bridge,meteor"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "faults are bridge, gcs" in out.stderr and "Traceback" not in out.stderr
