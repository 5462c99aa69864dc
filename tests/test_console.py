"""The operator's console: the compact ``gcs status --watch`` table (worst agents first, fits the
terminal), the one line per bring-up stage, and the progress line on a terminal or a pipe."""

from __future__ import annotations

import io

from hypothesis import given
from hypothesis import strategies as st

from gcs import console
from gcs.console import compact_status_table

_row = st.fixed_dictionaries(
    {
        "role": st.sampled_from(["boundary", "core", "follower"]),
        "link": st.sampled_from(["ok", "ok", "ok", "lost"]),
        "link_rate_hz": st.floats(0, 50),
        "mode": st.sampled_from(["GUIDED", "LAND", "STABILIZE", "RTL"]),
        "bridge": st.sampled_from(["active", "active", "active", "stale", "gone", "hold"]),
        "to_plan_m": st.one_of(st.none(), st.floats(0, 200)),
        "zone": st.sampled_from([None, "ok:120", "regenerated:0"]),
    }
)


def _status(rows: list[dict], events: int = 5) -> dict:
    return {
        "fleet": "default",
        "mission_version": 1,
        "phase": "coverage",
        "stage": "flying",
        "sim_time_s": 12.5,
        "converged_s": None,
        "agents": [{"id": k + 1, **r} for k, r in enumerate(rows)],
        "events": [
            {"t_s": float(k), "kind": "stage", "text": f"event {k} " + "x" * 200} for k in range(events)
        ],
    }


@given(rows=st.lists(_row, min_size=1, max_size=120), columns=st.integers(40, 200), lines=st.integers(8, 60))
def test_the_watch_table_fits_the_terminal_and_puts_the_worst_first(rows, columns: int, lines: int) -> None:
    text = compact_status_table(_status(rows), columns, lines)
    out = text.split("\n")
    assert len(out) <= lines and all(len(line) <= columns for line in out)
    shown = [int(line.split()[0]) for line in out[2:] if line[:4].strip().isdigit()]
    assert shown, text
    agents = {a["id"]: a for a in _status(rows)["agents"]}

    def badness(a: dict) -> tuple:
        return (
            a["link"] == "ok",
            a["bridge"] == "active",
            -(a["to_plan_m"] if a["to_plan_m"] is not None else 1e9),
        )

    # no agent left out is worse than one shown
    worst_left_out = min((badness(a) for i, a in agents.items() if i not in shown), default=None)
    if worst_left_out is not None:
        assert max(badness(agents[i]) for i in shown) <= worst_left_out
    assert [badness(agents[i]) for i in shown] == sorted(badness(agents[i]) for i in shown)
    if len(shown) < len(rows):
        assert f"{len(rows) - len(shown)} more" in text


def test_progress_updates_in_place_on_a_terminal_and_is_plain_lines_in_a_pipe(monkeypatch) -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, pipe = Tty(), io.StringIO()
    monkeypatch.setattr(console.sys, "stderr", tty)
    console.say("gcs up: converged")
    assert tty.getvalue() == console.CLEAR_LINE + "gcs up: converged\n"
    assert console.log_format().startswith(console.CLEAR_LINE)
    monkeypatch.setattr(console.sys, "stderr", pipe)
    console.say("gcs up: converged")
    assert pipe.getvalue() == "gcs up: converged\n"
    assert not console.log_format().startswith("\r")
