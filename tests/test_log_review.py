"""``gcs log`` on real logs, as a user runs it: summary, plot, export, repair, bad inputs."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest
from mcap.reader import NonSeekingReader, make_reader
from pymavlink.dialects.v20 import ardupilotmega as mav
from support import REPO, write_fleet

from fleet.fleetfile import load
from gcs import cli, logread, logreview
from gcs.recorder import FlightRecorder, dry_run_mission

DURATION_S = "16"  # the shaped vehicles of the 9-agent fleet settle in about 12 s


def gcs(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO
    )


@pytest.fixture(scope="module")
def dry(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A dry run of a 9-agent fleet recorded by ``gcs simulate --record``, and its JSON."""
    d = tmp_path_factory.mktemp("dry")
    fleet = write_fleet(d / "fleet.toml", 23000, layers=1)
    out = gcs(
        "simulate", "--fleet", str(fleet), "--duration-s", DURATION_S, "--json", str(d / "sim.json"),
        "--record", str(d / "flight.mcap"), "-q",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return d / "flight.mcap", json.loads((d / "sim.json").read_text())


def test_summary_agrees_with_simulate(dry: tuple[Path, dict]) -> None:
    log, sim = dry
    out = gcs("log", "summary", str(log), "--json")
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""  # a complete log: no warning
    doc = json.loads(out.stdout)
    f, s = doc["flight"], sim["flight"]
    tick = 1.0 / sim["mission"]["setpoint_rate_hz"]
    assert doc["complete"] and doc["source"] == "simulate" and doc["fleet"] == "test"
    assert doc["coverage_start_s"] == 0.0 and doc["coverage_start_from"] == "event"
    assert doc["grid"]["exact"] and f["rate_hz"] == s["rate_hz"]
    for key in ("converged_0p5_s", "converged_0p1_s"):
        assert s[key] is not None and abs(f[key] - s[key]) <= tick + 1e-9, key
    assert f["final_max_error_m"] == pytest.approx(s["final_max_error_m"], abs=1e-3)
    assert f["min_separation_m"] == pytest.approx(s["min_separation_m"], abs=1e-3)
    assert f["min_separation"]["agents"] == s["min_separation"]["agents"]
    assert f["min_separation"]["t_s"] == pytest.approx(s["min_separation"]["t_s"], abs=tick)
    assert f["duration_s"] == s["duration_s"]
    assert f["weights"]["final_max_error_to_desired"] == pytest.approx(
        s["weights"]["final_max_error_to_desired"], abs=1e-6
    )
    assert set(s) <= set(f)  # the same keys as simulate's flight section
    sim_agents = {a["id"]: a for a in sim["agents"]}
    for a in doc["agents"]:
        b = sim_agents[a["id"]]
        assert a["role"] == b["role"] and a["in_neighbours"] == b["in_neighbours"]
        assert a["desired_position"] == b["desired_position"]
        assert a["final_error_m"] == pytest.approx(b["final_error_m"], abs=1e-3)
        if a["role"] == "follower":
            assert a["final_weight_error"] == pytest.approx(b["final_weight_error"], abs=1e-6)
        assert a["link"]["setpoint_rate_hz"] == pytest.approx(sim["mission"]["setpoint_rate_hz"])
    assert [e["kind"] for e in doc["events"]] == ["coverage-start", "flight-end"]
    text = gcs("log", "summary", str(log))
    assert text.returncode == 0 and "converged to 0.5 m at" in text.stdout and "min separation" in text.stdout


@pytest.mark.slow
def test_plot_writes_the_figures(dry: tuple[Path, dict], tmp_path: Path, capsys) -> None:
    log, _ = dry
    out = gcs("log", "plot", str(log), "--out", str(tmp_path), "--agents", "6,7", "--weights", "8")
    assert out.returncode == 0, out.stderr
    for name in ("map.png", "error.png", "positions.png", "weights.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert cli.main(["log", "plot", str(log), "--out", str(tmp_path), "--weights", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "leader" in err[0]
    assert cli.main(["log", "plot", str(log), "--out", str(tmp_path), "--agents", "5,99"]) == 2
    assert "agent 99 is not in this fleet" in capsys.readouterr().err


def test_export_writes_one_csv_per_channel(dry: tuple[Path, dict], tmp_path: Path) -> None:
    log, sim = dry
    out = gcs("log", "export", str(log), "--csv", str(tmp_path))
    assert out.returncode == 0, out.stderr
    names = {p.name for p in tmp_path.glob("*.csv")}
    with open(log, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert names == {logreview.csv_name(t) for t in topics if not t.startswith("/scene/")}

    def rows(name: str) -> list[dict[str, str]]:
        with open(tmp_path / name, newline="") as f:
            return list(csv.DictReader(f))

    state = rows("agents.state.csv")
    assert list(state[0])[:6] == ["log_time_ns", "id", "v", "t", "wall", "pos.0"]
    ticks = int(float(DURATION_S) * sim["mission"]["setpoint_rate_hz"]) + 1
    assert len([r for r in state if r["id"] == "6"]) == ticks and len(state) == ticks * len(sim["agents"])
    cov = rows("agents.coverage.csv")
    nbrs = next(a for a in sim["agents"] if a["id"] == 6)["in_neighbours"]
    assert {f"weights.{j}" for j in nbrs} <= set(cov[0]) and "setpoint.2" in cov[0]
    six = [r for r in cov if r["id"] == "6"]
    assert len(six) == ticks and all(six[-1][f"weights.{j}"] for j in nbrs)
    assert len(rows("location.6.csv")) >= 2 * float(DURATION_S)
    targets = rows("ground_truth.targets.csv")
    assert len(targets) == sim["targets"]["count"]
    assert list(targets[0]) == [
        "log_time_ns",
        "known_to_agents",
        "source",
        "count",
        "targets.x",
        "targets.y",
        "targets.z",
        "targets.intensity",
    ]
    plan = rows("ground_truth.plan.csv")
    assert [int(r["agents.id"]) for r in plan] == list(range(1, len(sim["agents"]) + 1))
    tf = rows("tf.csv")
    assert {"transforms.child_frame_id", "transforms.translation.x"} <= set(tf[0])
    assert [r["kind"] for r in rows("events.csv")] == ["coverage-start", "flight-end"]


@pytest.mark.slow
def test_a_log_cut_short_is_summarized_with_a_warning_and_repaired(
    dry: tuple[Path, dict], tmp_path: Path, capsys
) -> None:
    log, _ = dry
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    linear, last = 0, 0
    with open(cut, "rb") as f:
        try:
            for _, _, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                linear += 1
                last = max(last, m.log_time)
        except Exception:
            pass
    assert linear > 0
    out = gcs("log", "summary", str(cut), "--json")
    assert out.returncode == 0, out.stderr
    # where 60 % of the file falls (inside a chunk or its message index) depends on the content
    assert "ends without its summary" in out.stderr
    assert re.search(r"\d+ bytes of a partial (chunk|message index) dropped", out.stderr), out.stderr
    doc = json.loads(out.stdout)
    assert (
        not doc["complete"]
        and doc["log"]["messages"] == linear
        and doc["log"]["end_s"] == pytest.approx(last / 1e9)
    )
    assert doc["flight"]["min_separation_m"] is not None
    fixed = tmp_path / "fixed.mcap"
    rep = gcs("log", "repair", str(cut), "--out", str(fixed))
    assert rep.returncode == 0, rep.stderr
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == linear
        assert sum(1 for _ in reader.iter_messages()) == linear
    again = logreview.summary_document(logreview.load(fixed))
    assert again.complete and again.warning is None and msgspec.to_builtins(again.flight) == doc["flight"]
    assert cli.main(["log", "repair", str(cut), "--out", str(cut)]) == 2
    assert "must not replace" in capsys.readouterr().err
    assert cut.read_bytes() == data[: int(len(data) * 0.6)]
    assert cli.main(["log", "repair", str(cut), "-q"]) == 0 and (tmp_path / "cut.repaired.mcap").is_file()


@pytest.mark.parametrize("command", ["summary", "plot", "export", "repair"])
def test_bad_inputs_give_exit_2_and_one_line(command: str, tmp_path: Path, capsys) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a flight log\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    extra = {
        "summary": [],
        "plot": ["--out", str(tmp_path / "p")],
        "export": ["--csv", str(tmp_path / "c")],
        "repair": [],
    }
    cases = (
        (tmp_path / "missing.mcap", "no such file"),
        (text, "not an MCAP file"),
        (empty, "empty"),
        (tmp_path, "folder"),
    )
    for bad, what in cases:
        assert cli.main(["log", command, str(bad), *extra[command]]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and what in lines[0] and lines[0].startswith(f"gcs log {command}: error:"), (
            lines
        )


def test_a_bad_input_in_a_real_process_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_text("hello")
    out = gcs("log", "summary", str(tmp_path / "x.mcap"))
    assert (
        out.returncode == 2
        and out.stderr.strip()
        == f"gcs log summary: error: {tmp_path / 'x.mcap'}: not an MCAP file (bad magic)"
    )


def test_help_of_every_log_command(capsys) -> None:
    for args, words in (
        (["log"], ("summary", "plot", "export", "repair")),
        (["log", "summary"], ("--json", "0.1 m")),
        (["log", "plot"], ("--agents", "--weights", "--out")),
        (["log", "export"], ("--csv", "log_time_ns")),
        (["log", "repair"], ("--out", "never replaced")),
    ):
        with pytest.raises(SystemExit) as done:
            cli.main([*args, "--help"])
        assert done.value.code == 0
        out = " ".join(capsys.readouterr().out.split())
        assert all(w in out for w in words), (args, out)


def test_progress_is_shown_on_large_files(
    dry: tuple[Path, dict], monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    log, _ = dry
    monkeypatch.setattr(logread, "PROGRESS_MIN_BYTES", 1)
    scan = logread.LogScan(log, progress=True)
    assert sum(1 for _ in scan) == scan.messages > 0
    err = capsys.readouterr().err
    assert "reading flight.mcap" in err and "100%" in err and "done" in err


def test_link_statistics_from_mavlink(tmp_path: Path) -> None:
    fleet = load(write_fleet(tmp_path / "fleet.toml", 22000, layers=1))
    rx = mav.MAVLink(None, 255, 190)
    links = {3: mav.MAVLink(None, 3, 1), 4: mav.MAVLink(None, 4, 1)}
    path = tmp_path / "links.mcap"
    with FlightRecorder(path, fleet, source="live") as rec:
        rec.mission(0, dry_run_mission(fleet))
        for k in range(100):  # 10 Hz for 10 s; vehicle 3 numbers its messages and 10 are lost
            t = k * 100_000_000
            if k % 10 != 5:
                links[3].seq = k % 256
                rec.mavlink(
                    t, 3, rx.parse_buffer(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3).pack(links[3]))[0]
                )
            if k < 50 or k >= 80:  # vehicle 4 never advances its sequence and goes silent for 3 s
                rec.mavlink(
                    t, 4, rx.parse_buffer(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3).pack(links[4]))[0]
                )
            sp = mav.MAVLink_set_position_target_local_ned_message(
                0, 3, 1, 1, 0b110111111000, 1, 2, -10, *[0] * 8
            )
            sp.pack(rx)
            rec.mavlink(t, 3, sp, direction="tx")
    doc = logreview.summary_document(logreview.load(path))
    by_id = {a.id: a.link for a in doc.agents}
    three, four = by_id[3], by_id[4]
    assert three.mavlink_rx == 90 and three.mavlink_seq_gaps == 10 and three.mavlink_tx == 100
    assert three.mavlink_loss_fraction == pytest.approx(0.1)
    assert three.setpoint_source == "SET_POSITION_TARGET_LOCAL_NED"
    assert three.setpoint_rate_hz == pytest.approx(10.0)
    assert four.mavlink_loss_fraction is None and four.mavlink_seq_duplicates == 69
    assert four.mavlink_longest_silence_s == pytest.approx(3.1)
    assert by_id[5].mavlink_rx is msgspec.UNSET


def _chunk_offsets(data: bytes) -> list[int]:
    """Offsets of the chunk records of a whole MCAP file, from its own summary."""
    import io

    reader = make_reader(io.BytesIO(data))
    return sorted(ci.chunk_start_offset for ci in reader.get_summary().chunk_indexes)


@pytest.mark.parametrize("where", ["payload", "header"])
def test_a_chunk_damaged_in_the_middle_is_reported_and_reading_goes_on(
    dry: tuple[Path, dict], tmp_path: Path, where: str
) -> None:
    """A flipped byte inside a chunk's compressed records (its CRC no longer matches), or in a
    chunk's length field (the reader loses its place): the summary says the file is corrupt and
    where, drops that chunk only, and reads every later one."""
    log, _ = dry
    data = bytearray(log.read_bytes())
    offsets = _chunk_offsets(bytes(data))
    assert len(offsets) >= 6
    k = len(offsets) // 2
    victim, after = offsets[k], offsets[k + 1]
    total = sum(1 for _ in logread.LogScan(log))
    if where == "payload":
        data[victim + 60] ^= 0xFF  # inside the compressed records
    else:
        data[victim + 1 : victim + 9] = (2**40).to_bytes(8, "little")  # a length past the end
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = gcs("log", "summary", str(bad), "--json")
    assert out.returncode == 0, out.stderr
    assert f"corrupt at byte {victim}" in out.stderr and "went on at the next valid chunk" in out.stderr
    doc = json.loads(out.stdout)
    assert [c["at_byte"] for c in doc["corruptions"]] == [victim]
    resumed = doc["corruptions"][0]["resumed_at_byte"]
    # past the damaged chunk: at once (its length was whole), or at the next chunk found
    assert victim < resumed <= after if where == "payload" else resumed == after
    got = doc["log"]["messages"]
    assert 0.6 * total < got < total  # one chunk's messages lost, not every later one
    assert doc["log"]["end_s"] == pytest.approx(logreview.summary_document(logreview.load(log)).log.end_s)
