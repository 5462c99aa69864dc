"""The JSON documents the commands write (``gcs plan``, ``gcs simulate``, ``gcs log summary``,
``gcs up``) against their one definition: each file validates against the JSON schema generated
from its Struct, decodes to that Struct, and encodes back to the very same bytes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import msgspec
import numpy as np
import pytest
from support import CUBE_FLEET

from fleet import documents, flightdocuments, processreports
from fleet.documentschemas import DOCUMENT_SCHEMAS, document_schema, schema_file_name, write_schemas
from fleet.fleetfile import load
from gcs import cli, logreview, report
from gcs.braking import braking_report
from gcs.convergence import Convergence
from gcs.mission import plan_for
from gcs.supervisor import own_resources
from gcs.upsummary import flight_summary, print_summary, stats_files

SIM_DURATION_S = "2"


def validator(format_name: str) -> jsonschema.Draft202012Validator:
    schema = json.loads(document_schema(format_name))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def check_document(data: bytes, struct: type) -> msgspec.Struct:
    """``data`` (a document's file) is valid by its format's schema, decodes to ``struct`` and
    encodes back to itself; returns the decoded Struct."""
    raw = json.loads(data)
    assert DOCUMENT_SCHEMAS[raw["format"]] is struct
    errors = sorted(validator(raw["format"]).iter_errors(raw), key=lambda e: list(e.path))
    assert not errors, [f"{list(e.path)}: {e.message}" for e in errors[:5]]
    doc = msgspec.json.decode(data, type=struct)
    assert report.encode_json(doc) == data  # every key, its order and every number as written
    return doc


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The built-in default mission planned, flown for a moment (with its flight log) and the
    log summarized, as a user runs them (in process)."""
    d = tmp_path_factory.mktemp("docs")
    assert cli.main(["plan", "--json", str(d / "plan.json"), "-q"]) == 0
    sim = ["simulate", "--duration-s", SIM_DURATION_S, "--json", str(d / "sim.json")]
    assert cli.main([*sim, "--record", str(d / "sim.mcap"), "-q"]) == 0
    assert cli.main(["log", "summary", str(d / "sim.mcap"), "--out", str(d / "summary.json"), "-q"]) == 0
    return d


def test_gcs_plan_writes_its_schema_s_document(written: Path) -> None:
    doc = check_document((written / "plan.json").read_bytes(), documents.PlanDocument)
    assert doc.format == documents.PLAN_FORMAT and len(doc.agents) == 57
    leader, follower = doc.agents[0], doc.agents[-1]
    assert leader.role == "boundary" and leader.zone_state is msgspec.UNSET
    assert follower.role == "follower" and follower.placement in ("clear", "pushed", "blocked")
    raw = json.loads((written / "plan.json").read_text())
    assert "zone_state" not in raw["agents"][0] and "flight" not in raw


def test_gcs_simulate_writes_its_schema_s_document(written: Path) -> None:
    doc = check_document((written / "sim.json").read_bytes(), documents.SimulateDocument)
    assert doc.format == documents.SIMULATE_FORMAT and doc.vehicle_model == "arducopter"
    assert doc.flight.duration_s == pytest.approx(float(SIM_DURATION_S))
    assert all(a.final_weights is not msgspec.UNSET for a in doc.agents if a.role == "follower")
    assert all(a.final_weights is msgspec.UNSET for a in doc.agents if a.role != "follower")
    # the plan's part is gcs plan's document
    plan = json.loads((written / "plan.json").read_text())
    sim = json.loads((written / "sim.json").read_text())
    for key in ("fleet", "fleet_file", "mission", "targets"):
        assert sim[key] == plan[key]
    assert [a["desired_position"] for a in sim["agents"]] == [a["desired_position"] for a in plan["agents"]]


def test_gcs_log_summary_writes_its_schema_s_document(written: Path) -> None:
    data = (written / "summary.json").read_bytes()
    doc = check_document(data, flightdocuments.SummaryDocument)
    assert doc.complete and doc.ground_truth.plan and doc.ground_truth.targets
    # the flight has the keys of gcs simulate's, and the agent farthest from the plan
    sim = json.loads((written / "sim.json").read_text())
    assert list(json.loads(data)["flight"]) == [*sim["flight"], "final_max_error_agent"]
    # what summary_document returns is what the file holds; the text reads the Struct as the file
    again = logreview.summary_document(logreview.load(written / "sim.mcap"))
    assert report.encode_json(again) == data
    assert logreview.summary_text(again) == logreview.summary_text(json.loads(data))


def test_a_document_off_its_definition_fails_its_schema(written: Path) -> None:
    sim = json.loads((written / "sim.json").read_text())
    check = validator(documents.SIMULATE_FORMAT)
    assert check.is_valid(sim)
    for broken in (
        {k: v for k, v in sim.items() if k != "flight"},
        {**sim, "format": documents.PLAN_FORMAT},
        {**sim, "agents": [{**sim["agents"][0], "final_error_m": "far"}]},
        {**sim, "plan": {**sim["plan"], "separation": {**sim["plan"]["separation"], "guaranteed": 1}}},
    ):
        assert not check.is_valid(broken)
        with pytest.raises(msgspec.ValidationError):
            msgspec.json.decode(json.dumps(broken), type=documents.SimulateDocument)


def _bridge_stats(agent: int) -> processreports.BridgeReport:
    """One bridge's ``--stats-json`` entry, as agent_bridge.cli.bridge_summary makes it."""
    return processreports.BridgeReport(
        id=agent,
        setpoints=380,
        due=400,
        active_wall_s=20.0,
        decisions=390,
        queries=12,
        stale_events=0,
        separation_acts=3,
        nearby_stale=0,
        mavlink_rejected=0,
        latency_ms_p50=10.0,
        latency_ms_p99=40.0,
        latency_ms=[8.0, 10.0, 40.0],
        reaction_ms=[1.0, 2.0],
    )


def _up_inputs(tmp_path: Path, with_flight: bool) -> dict:
    """What a ground station knows at the end of a flight of the default mission: its plan, a
    flight record closing on the plan, its events, the children's resources and stats files."""
    fleet = load(None)
    targets = fleet.targets()
    plan = plan_for(fleet, targets)
    desired = plan.desired_positions
    conv = Convergence(lambda kind, text: None)
    start_s = 100.0
    if with_flight:
        for k in range(60):
            offset = 2.0 * np.exp(-k / 10.0)
            conv.add(start_s + 0.05 * k, start_s, desired + offset, desired, True, desired)
    flight = conv.metrics(
        desired, targets, fleet.mission.dim, braking_report(5.0, {1: 500.0, 2: 250.0, 3: None})
    )
    positions = desired.copy()
    positions[4] = np.nan  # a vehicle the gcs never saw
    work = tmp_path / "work"
    work.mkdir()
    sitl = processreports.SitlReport(
        vehicles=57,
        sim_time_s=140.0,
        wall_s=144.3,
        real_time_factor=0.97,
        speedup=1.0,
        overruns=2,
        min_separation_m=1.66,
        min_separation_t_s=103.25,
        min_separation_agents=[9, 18],
        messages=10_000,
        setpoints=9_000,
        commands=200,
        refused=0,
        foreign=0,
        impaired=0,
        dropped=0,
        sensor_answers=300,
        sensor_rejected=0,
    )
    (work / "sitl.json").write_bytes(processreports.encode(sitl))
    bridges = processreports.BridgeReportFile(
        bridges=[_bridge_stats(a) for a in range(1, 5)], rejected_payloads=0, late_ticks=[(1.5, 12.0)]
    )
    (work / "bridges-1-4.json").write_bytes(processreports.encode(bridges))
    events = [
        {"t_s": 0.0, "wall": 1.7e9, "kind": "stage", "text": "arm done"},
        {
            "t_s": 1.5,
            "wall": 1.7e9 + 1.5,
            "kind": "separation",
            "text": "WARNING: 1 vehicle(s) brake softer (m/s²)",
        },
    ]
    resources = {
        "sitl": {"processes": 1, "cpu_s": 20.0, "peak_rss_mb_max": 90.0, "peak_rss_mb_total": 90.0},
        "gcs": own_resources(),
        "_coverage_cores": 1.25,
    }
    return {
        "fleet": fleet,
        "plan": plan,
        "targets": targets,
        "positions": positions,
        "flight": flight,
        "events": events,
        "coverage_start_sim_s": start_s,
        "resources": resources,
        "wall_s": 40.0,
        "reason": "converged at 2.50 s",
        "stats": stats_files(work),
    }


def test_gcs_up_s_summary_is_its_schema_s_document(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    doc = flight_summary(**_up_inputs(tmp_path, with_flight=True))
    doc.recorder = flightdocuments.RecorderStats(
        path="flight.mcap", messages=1000, bytes=50_000, dropped=0, channels=12, timer_flushes=3, closed=True
    )
    data = report.encode_json(doc)
    check_document(data, flightdocuments.UpDocument)
    raw = json.loads(data)
    assert list(raw) == [
        "format",
        "fleet",
        "fleet_file",
        "outcome",
        "mission",
        "plan",
        "agents",
        "flight",
        "events",
        "processes",
        "resources",
        "recorder",
    ]
    f = raw["flight"]
    # the sitl's ground truth in place of the gcs's view, which comes last beside it
    assert f["min_separation_m"] == f["min_horizontal_separation_m"] == 1.66
    assert f["min_separation"] == {
        "t_s": 3.25,
        "agents": [9, 18],
        "source": "sitl: horizontal, airborne vehicles at one altitude, every physics step, whole flight",
    }
    assert list(f)[-2:] == ["min_separation_observed_m", "min_separation_observed"]
    assert "source" not in f["min_separation_observed"] and "source" not in f["min_separation_3d"]
    assert f["braking"] == {
        "param": "WPNAV_ACCEL",
        "brake_m_s2": 5.0,
        "checked": 2,
        "under": {"2": 2.5},
        "unknown": [3],
        "ok": False,
    }
    assert raw["agents"][4]["final_position"] is None and raw["agents"][0]["final_position"] is not None
    assert "final_error_m" not in raw["agents"][0]
    assert raw["processes"]["bridges"]["reported"] == 4 and raw["processes"]["sitl"]["overruns"] == 2
    assert set(raw["resources"]["by_kind"]) == {"sitl", "gcs"} and raw["resources"]["coverage_cores"] == 1.25
    print_summary(doc)
    err = capsys.readouterr().err
    assert "brake softer than the separation counts on" in err
    # the summary's two tables: the flight's rows, then one row per process kind and the total
    assert re.search(r"\n  sitl +0\.97x real time over the run, 2 overruns\n", err), err
    assert re.search(r"\n  process +count +CPU s +peak RSS each +in all\n", err), err
    assert re.search(r"\n  all +\d+ +[0-9.]+ .*cores on average, 1\.25 while covering", err), err


def test_gcs_up_s_summary_before_coverage_has_an_empty_flight(tmp_path: Path) -> None:
    inputs = _up_inputs(tmp_path, with_flight=False)
    (tmp_path / "work" / "sitl.json").unlink()
    inputs["stats"] = stats_files(tmp_path / "work")
    doc = flight_summary(**inputs)
    data = report.encode_json(doc)
    check_document(data, flightdocuments.UpDocument)
    raw = json.loads(data)
    assert raw["flight"] == {} and "sitl" not in raw["processes"] and "recorder" not in raw
    print_summary(doc)


def test_a_child_killed_while_writing_its_stats_costs_only_its_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """A half-written or foreign ``--stats-json`` file is left out and said; the summary of the
    rest is still written (it was a traceback, and the summary was lost)."""
    inputs = _up_inputs(tmp_path, with_flight=True)
    work = tmp_path / "work"
    whole = json.loads(next(work.glob("bridge*.json")).read_text())
    (work / "bridges-99.json").write_text(json.dumps(whole)[:40])
    (work / "bridges-98.json").write_text('{"bridges": [{"id": 1}]}')  # a field short
    (work / "sitl.json").write_bytes(b"\xff\xfe")
    inputs["stats"] = stats_files(work)
    err = capsys.readouterr().err
    assert "bridges-99.json left out of the summary" in err and "bridges-98.json" in err
    assert "sitl.json left out of the summary" in err
    raw = json.loads(report.encode_json(flight_summary(**inputs)))
    assert raw["processes"]["bridges"]["reported"] == 4 and "sitl" not in raw["processes"]


def test_the_schemas_are_written_as_files(tmp_path: Path) -> None:
    written = write_schemas(tmp_path)
    assert [p.name for p in written] == [schema_file_name(name) for name in DOCUMENT_SCHEMAS]
    for path, name in zip(written, DOCUMENT_SCHEMAS, strict=True):
        schema = json.loads(path.read_text())
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["title"] == name and schema["properties"]["format"] == {"enum": [name]}


def test_a_3d_mission_s_plan_says_it_is_algorithm_1_s_own(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """Its leaders stand above one another (0 m apart horizontally): the plan names two distinct
    agents for its closest pair, and says that 3-D followers are not placed clear of others."""
    (tmp_path / "cube.toml").write_text(CUBE_FLEET)
    out = tmp_path / "plan.json"
    assert cli.main(["plan", "--fleet", str(tmp_path / "cube.toml"), "--json", str(out)]) == 0
    doc = msgspec.json.decode(out.read_bytes(), type=documents.PlanDocument)
    a, b = doc.plan.separation.min_pair
    assert a != b and doc.plan.separation.min_pair_m == 0.0
    assert "followers are placed clear of each other on 2-D missions only" in capsys.readouterr().err
