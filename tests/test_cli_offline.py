"""``gcs plan`` and ``gcs simulate`` as a user runs them: real processes, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covernet.separation import SeparationParams, range_speed_m_s
from covernet.targets import builtin, write_csv

REPO = Path(__file__).resolve().parent.parent


def gcs(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO
    )


def test_help_lists_the_commands() -> None:
    out = gcs("--help")
    assert out.returncode == 0
    assert "plan" in out.stdout and "simulate" in out.stdout
    sim = gcs("simulate", "--help")
    assert sim.returncode == 0 and "--duration-s" in sim.stdout and "--plot" in sim.stdout


def test_plan_writes_the_issue_shape(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    proc = gcs("plan", "--fleet", "deploy/fleet.toml", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    agents = {a["id"]: a for a in doc["agents"]}
    assert len(agents) == 57
    a41 = agents[41]
    assert a41["role"] == "follower" and a41["layer"] == 3 and a41["in_neighbours"] == [5, 32, 34]
    assert set(a41["desired_weights"]) == {"5", "32", "34"}
    assert sum(a41["desired_weights"].values()) == pytest.approx(1.0)
    assert len(a41["desired_position"]) == 3 and a41["desired_position"][2] == pytest.approx(10.0)
    assert agents[1]["role"] == "boundary" and agents[5]["role"] == "core"
    assert agents[3]["desired_position"] == [50.0, 50.0, 10.0]
    assert "flight" not in doc


@pytest.mark.slow
def test_simulate_converges_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "sim.json"
    plots = tmp_path / "plots"
    proc = gcs("simulate", "--json", str(out), "--plot", str(plots), "--duration-s", "25")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    flight = doc["flight"]
    # ArduCopter-shaped vehicles (10 m/s, 5 m/s²) from the take-off grid: 14.6 s measured; they
    # fly up to 12.4 m/s (WPNAV_SPEED and the tracking law's overshoot), within what the
    # proximity sensor's range lets them stop from
    assert doc["vehicle_model"] == "arducopter"
    assert flight["converged_0p1_s"] is not None and flight["converged_0p1_s"] <= 19.0
    assert flight["max_speed_m_s"] <= range_speed_m_s(SeparationParams())
    assert flight["min_horizontal_separation_m"] >= 1.0
    assert flight["converged_0p5_s"] <= flight["converged_0p1_s"]
    assert flight["final_max_error_m"] < 0.1
    assert flight["unsettled"] == [] and "not settled" not in proc.stderr
    assert flight["weights"]["all_positive"]
    assert flight["weights"]["final_max_sum_error"] < 1e-9
    assert flight["lloyd_locational_cost"] <= flight["plan_locational_cost"] + 1e-9
    for name in ("map.png", "error.png", "positions.png", "weights.png"):
        data = (plots / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    for agent in doc["agents"]:
        assert np.linalg.norm(np.subtract(agent["final_position"], agent["desired_position"])) < 0.1


@pytest.mark.slow
def test_the_paper_s_loop_converges_as_the_paper_says(tmp_path: Path) -> None:
    """The paper's 4th-order loop on the raw setpoints (no autopilot limits): about 12 s."""
    out = tmp_path / "paper.json"
    proc = gcs("simulate", "--json", str(out), "--duration-s", "20", "--vehicle-model", "paper")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    flight = doc["flight"]
    assert doc["vehicle_model"] == "paper"
    assert flight["converged_0p1_s"] is not None and flight["converged_0p1_s"] <= 12.5  # 12.35 s
    assert flight["max_speed_m_s"] > 13.0  # faster than the separation's physics keeps up with


@pytest.mark.slow
def test_targets_override_replaces_the_world(tmp_path: Path) -> None:
    csv = tmp_path / "t.csv"
    write_csv(builtin("triangle", count=300, seed=9, scale_m=50.0), csv)
    default = tmp_path / "a.json"
    replaced = tmp_path / "b.json"
    assert gcs("plan", "--json", str(default)).returncode == 0
    proc = gcs("plan", "--targets", str(csv), "--json", str(replaced))
    assert proc.returncode == 0, proc.stderr
    a = json.loads(default.read_text())
    b = json.loads(replaced.read_text())
    assert b["targets"]["count"] == 300 and b["targets"]["source"] == str(csv)
    assert a["agents"][40]["desired_position"] != b["agents"][40]["desired_position"]


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        ("x,y,z,intensity\n1,2,0,0.5\n1,2,0\n", "line 3: expected 4 fields"),
        ("x,y,intensity\n1,2,0.5\n", "line 1: the header must be x,y,z,intensity"),
        ("x,y,z,intensity\n1,2,0,nan\n", "line 2: values must be finite"),
        ("x,y,z,intensity\n1,2,0,0\n", "line 2: intensity 0 is outside (0, 1]"),
    ],
)
def test_bad_target_file_is_one_line_exit_2(tmp_path: Path, content: str, expect: str) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    out = tmp_path / "x.json"
    proc = gcs("plan", "--targets", str(csv), "--json", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_bad_fleet_file_is_one_line_exit_2(tmp_path: Path) -> None:
    fleet = tmp_path / "f.toml"
    fleet.write_text(
        '[fleet]\nname = "x"\n[mission]\nboundary = [[0,0],[10,0],[10,10],[0,10]]\ncore = [5,5]\nlayers = 0\n'
    )
    proc = gcs("simulate", "--fleet", str(fleet), "--json", str(tmp_path / "x.json"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "mission.layers" in proc.stderr


@pytest.mark.parametrize("program", ["sitl", "agent_bridge"])
def test_other_entry_points_answer_help(program: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", f"{program}.cli", "--help"], capture_output=True, text=True, cwd=REPO
    )
    assert proc.returncode == 0 and "usage" in proc.stdout


@pytest.mark.slow
def test_every_hostile_file_gets_a_one_line_error_and_exit_2(tmp_path: Path) -> None:
    """What an attacker or a slip of the hand hands the programs: a TOML 100,000 levels deep, a
    boundary at 1e300, a key file that is /dev/zero, a target at 1e300, a negative seed."""
    text = (REPO / "deploy" / "fleet.toml").read_text()
    files = {
        "deep": text + "\n[x]\ny = " + "[" * 100_000 + "]" * 100_000 + "\n",
        "far": text.replace("[50.0, 50.0]", "[1e300, 50.0]"),
        "zero-key": text.replace("[vehicles]\n", '[vehicles]\nsigning_key_file = "/dev/zero"\n'),
        "seed": text.replace("seed = 1", "seed = -1"),
    }
    assert all(body != text for body in files.values())
    csv = tmp_path / "far.csv"
    csv.write_text("x,y,z,intensity\n1e300,0,0,1\n1,2,0,1\n")
    runs = {name: ["--fleet", str(tmp_path / f"{name}.toml")] for name in files}
    runs["far-target"] = ["--targets", str(csv)]
    for name, body in files.items():
        (tmp_path / f"{name}.toml").write_text(body)
    for name, args in runs.items():
        out = gcs("plan", *args, "--json", str(tmp_path / "plan.json"), timeout=60)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2, (name, out.stderr[-2000:])
        assert len(lines) == 1 and lines[0].startswith("gcs plan: error: "), (name, lines[-5:])


def test_gcs_run_leaves_on_a_bug_instead_of_hanging(monkeypatch, capsys) -> None:
    """After an unexpected error in its loop the gcs used to print it and stay up, its liveliness
    token alive, answering nothing. Now it says so, closes the gcs and its session (the token
    goes, so the bridges apply the mission's on_gcs_loss) and exits 1. The session and the gcs
    are stand-ins here: this is a test of cmd_run's own handling."""
    import argparse
    import signal

    from gcs import live

    closed: list[str] = []

    class Session:
        def close(self) -> None:
            closed.append("session")

    class Station:
        stage_failed = None

        def __init__(self, *args, **kwargs) -> None:
            pass

        def step(self) -> None:
            raise RuntimeError("a bug")

        def close(self) -> None:
            closed.append("gcs")

    monkeypatch.setattr(live, "open_client", lambda *a, **k: Session())
    monkeypatch.setattr(live, "GroundStation", Station)
    handlers = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    args = argparse.Namespace(
        fleet=None,
        targets=None,
        zenoh=None,
        zenoh_timeout_s=1.0,
        record=None,
        time_scale=1.0,
        no_bring_up=False,
    )
    try:
        assert live.cmd_run(args) == 1
    finally:
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])
    assert closed == ["gcs", "session"]
    err = capsys.readouterr().err
    assert "RuntimeError: a bug" in err and "on_gcs_loss = 'continue'" in err


def test_an_update_nested_too_deeply_is_refused_with_a_reason(tmp_path: Path) -> None:
    """``cmd/update`` with a 100 kB nested TOML raised RecursionError, which nothing caught."""
    import types

    from fleet.fleetfile import load
    from gcs.daemon import GroundStation

    path = tmp_path / "fleet.toml"
    path.write_text((REPO / "deploy" / "fleet.toml").read_text())
    station = types.SimpleNamespace(fleet=load(path))
    deep = b"[x]\ny = " + b"[" * 50_000 + b"]" * 50_000 + b"\n"
    out = GroundStation._update_from(station, deep)
    assert out["ok"] is False and "nested too deeply" in out["error"], out
    assert str(tmp_path) not in out["error"] and not list(tmp_path.glob(".update-*"))
