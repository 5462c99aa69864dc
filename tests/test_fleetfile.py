"""The fleet file loader: the default mission, and a one-line error naming the field for each
kind of bad file."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import CUBE_FLEET

from covernet.errors import CovernetError
from fleet.errors import FleetError, FleetFileError
from fleet.fleetfile import DEFAULT_FLEET_PATH, load
from gcs.mission import mission_for, plan_for

MINIMAL = """
[fleet]
name = "t"
[mission]
boundary = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]
core = [20.0, 20.0]
layers = 2
"""


def write(tmp_path: Path, text: str, name: str = "fleet.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_default_mission_is_the_papers_fleet() -> None:
    fleet = load()
    assert fleet.path == DEFAULT_FLEET_PATH
    assert fleet.name == "default"
    assert fleet.network.n_agents == 57
    assert fleet.mission.layers == 3
    assert fleet.mission.altitude_m == 10.0
    np.testing.assert_allclose(fleet.mission.boundary, [[-50, -50], [50, -50], [50, 50], [-50, 50]])
    np.testing.assert_allclose(fleet.mission.core, [0, 0])
    assert fleet.world.targets == "ellipse"
    assert fleet.network.neighbours_of(41) == (5, 32, 34)
    # vehicle i listens on base + 10 (i - 1), system id i
    assert [(v.system_id, v.port) for v in fleet.vehicles[:3]] == [(1, 5760), (2, 5770), (3, 5780)]
    assert fleet.vehicles[-1].port == 5760 + 10 * 56
    spawn = fleet.spawn_positions()
    assert spawn.shape == (57, 3)
    assert np.all(spawn[:, 2] == 10.0)
    # a compact grid: every spawn within the 5 m grid's extent
    assert np.abs(spawn[:, :2]).max() <= 20.0
    targets = fleet.targets()
    assert len(targets) == 500


def test_minimal_file_takes_defaults(tmp_path: Path) -> None:
    fleet = load(write(tmp_path, MINIMAL))
    assert fleet.network.n_agents == 4 + 1 + 4 * 4
    assert fleet.mission.epsilon == pytest.approx(1e-3)
    assert fleet.mission.centroid == "weighted"
    assert fleet.zenoh.router == "tcp/127.0.0.1:7447"
    assert fleet.vehicles[0].host == "127.0.0.1"
    # builtin shapes are placed around the core, inside the polygon
    pos = fleet.targets().positions
    assert (pos[:, :2] > 0).all() and (pos[:, :2] < 40).all()


def test_gains_by_role_and_by_mission(tmp_path: Path) -> None:
    fleet = load(write(tmp_path, MINIMAL + "pole = -2.0\n[mission.followers]\ngains = [8, 24, 32, 16]\n"))
    np.testing.assert_allclose(fleet.mission.leader_gains.as_array(), [8, 24, 32, 16])
    np.testing.assert_allclose(fleet.mission.follower_gains.as_array(), [8, 24, 32, 16])
    fleet = load(write(tmp_path, MINIMAL + "poles = [[-1, 1], [-1, -1], -2, -3]\n"))
    np.testing.assert_allclose(np.sort(fleet.mission.leader_gains.poles().real), [-3, -2, -1, -1], atol=1e-9)


def test_csv_world_relative_to_the_fleet_file(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("x,y,z,intensity\n10,10,0,1\n30,30,0,0.5\n")
    fleet = load(write(tmp_path, MINIMAL + '[world]\ntargets = "t.csv"\n'))
    assert len(fleet.targets()) == 2


@pytest.mark.parametrize(
    ("extra", "replace", "field"),
    [
        (
            "",
            (
                "[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]",
                "[[0, 0], [40, 0], [20, 5], [40, 40], [0, 40]]",
            ),
            "mission.boundary",
        ),
        ("", ("core = [20.0, 20.0]", "core = [60.0, 20.0]"), "mission.core"),
        ("", ("core = [20.0, 20.0]", "core = [0.0, 20.0]"), "mission.core"),
        (
            "",
            (
                "[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]",
                "[[0, 0], [20, 0], [40, 0], [40, 40], [0, 40]]",
            ),
            "mission.boundary",
        ),
        (
            "",
            ("[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]", "[[0, 0], [0, 40], [40, 40], [40, 0]]"),
            "mission.boundary",
        ),
        ("", ("layers = 2", "layers = 0"), "mission.layers"),
        ("", ("layers = 2", "layers = 2.5"), "mission.layers"),
        ("", ("layers = 2", 'layers = "two"'), "mission.layers"),
        ("", ('name = "t"', 'name = "bad name/with slash"'), "fleet.name"),
        ("pole = 1.0\n", None, "mission.pole"),
        ("[mission.separation]\nmin_m = -1.0\n", None, "mission.separation.min_m"),
        ('[mission.separation]\nenabled = "yes"\n', None, "mission.separation.enabled"),
        ("[mission.separation]\nsense_m = 1.0\n", None, "mission.separation"),
        ("[mission.separation]\nspeed = 1.0\n", None, "mission.separation.speed"),
        ("[mission.separation]\nmax_speed_m_s = -1.0\n", None, "mission.separation.max_speed_m_s"),
        ("gains = [1, 1, 1, 1]\n", None, "mission.gains"),
        ("pole = -1.0\ngains = [1, 2, 3, 4]\n", None, "mission.gains"),
        ("epsilon = 0.5\n", None, "mission.epsilon"),
        ('on_gcs_loss = "land"\n', None, "mission.on_gcs_loss"),
        ("altitude_m = -3\n", None, "mission.altitude_m"),
        ("colour = 3\n", None, "mission.colour"),
        ('[world]\ntargets = "missing.csv"\n', None, "world.targets"),
        ("[world]\ncount = 0\n", None, "world.count"),
        ("[world.home]\nlatitude_deg = 100\n", None, "world.home.latitude_deg"),
        ("[vehicles]\nmavlink_base_port = 65530\n", None, "vehicles.mavlink_base_port"),
        ('[vehicles]\nsigning_key = "00ff"\n', None, "vehicles.signing_key"),
        ('[vehicles]\nsigning_key_file = "missing.key"\n', None, "vehicles.signing_key_file"),
        ('[vehicles]\nspawn = "list"\n', None, "vehicles.vehicle"),
        ("[vehicles]\n[[vehicles.vehicle]]\nid = 99\n", None, "vehicles.vehicle[0].id"),
        ('[zenoh]\nrouter = "127.0.0.1:7447"\n', None, "zenoh.router"),
        ("[extra]\nx = 1\n", None, "extra"),
    ],
)
def test_bad_fleet_files_name_the_field(
    tmp_path: Path, extra: str, replace: tuple[str, str] | None, field: str
) -> None:
    text = MINIMAL
    if replace:
        assert replace[0] in text
        text = text.replace(replace[0], replace[1])
    path = write(tmp_path, text + extra)
    with pytest.raises(FleetFileError) as info:
        load(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}:"), message


def test_bad_target_file_names_the_line(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("x,y,z,intensity\n10,10,0,1\n30,30,0,1.5\n")
    fleet = load(write(tmp_path, MINIMAL + '[world]\ntargets = "t.csv"\n'))
    with pytest.raises(
        FleetFileError, match=r"world.targets: .*t.csv line 3: intensity 1.5 is outside \(0, 1\]"
    ):
        fleet.targets()


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FleetFileError, match="not valid TOML"):
        load(write(tmp_path, "[fleet\nname="))
    with pytest.raises(FleetFileError, match="no such fleet file"):
        load(tmp_path / "absent.toml")


def test_shared_endpoint_and_close_spawns_are_refused(tmp_path: Path) -> None:
    text = MINIMAL + "[vehicles]\n[[vehicles.vehicle]]\nid = 2\nport = 5760\n"
    with pytest.raises(FleetFileError, match="agents 1 and 2 share the endpoint"):
        load(write(tmp_path, text))
    with pytest.raises(FleetFileError, match=r"spawn 0\.50 m apart"):
        load(write(tmp_path, MINIMAL + "[vehicles]\nspacing_m = 0.5\n"))


def test_large_fleet_maps_system_ids_below_255(tmp_path: Path) -> None:
    fleet = load(write(tmp_path, MINIMAL.replace("layers = 2", "layers = 5")))
    assert fleet.network.n_agents == 5 + 4 * 121
    ids = [v.system_id for v in fleet.vehicles]
    assert max(ids) <= 254 and min(ids) >= 1
    assert len({v.port for v in fleet.vehicles}) == fleet.network.n_agents


def test_polyhedron_mission(tmp_path: Path) -> None:
    fleet = load(write(tmp_path, CUBE_FLEET))
    assert fleet.mission.dim == 3
    assert fleet.network.in_neighbours.shape == (12, 4)  # 12 boundary triangles, tetrahedral zones
    pos = fleet.targets().positions
    assert (np.abs(pos[:, :2]) < 10).all() and (pos[:, 2] > 0).all() and (pos[:, 2] < 20).all()


# --- hostile files: a one-line error naming the field, never a traceback ----------------------------

_NUMBER = re.compile(r"(?<![\w.])-?\d+(\.\d+)?(e-?\d+)?(?![\w.])")
_DEFAULT_TEXT = DEFAULT_FLEET_PATH.read_text()
_NUMBERS = list(_NUMBER.finditer(_DEFAULT_TEXT))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    which=st.integers(0, len(_NUMBERS) - 1),
    value=st.sampled_from(["1e300", "-1e300", "0", "-1", "1e-300", "0.5", "100000", "2e9", "-0.0"])
    | st.floats(allow_nan=False, allow_infinity=False).map(repr)
    | st.integers(-(2**70), 2**70).map(str),
)
def test_any_number_of_the_default_mission_made_hostile_is_a_clean_error(
    tmp_path: Path, which: int, value: str
) -> None:
    """Every number of deploy/fleet.toml in turn replaced by an extreme one: the file loads and
    plans, or it is refused with a FleetError or CovernetError (one line), nothing else."""
    m = _NUMBERS[which]
    path = write(tmp_path, _DEFAULT_TEXT[: m.start()] + value + _DEFAULT_TEXT[m.end() :])
    try:
        fleet = load(path)
        plan_for(fleet, fleet.targets())
        mission_for(fleet, 1, "coverage").encode()
    except (FleetError, CovernetError) as exc:
        assert "\n" not in str(exc)


def test_a_file_too_deep_or_too_large_is_refused_in_one_line(tmp_path: Path) -> None:
    deep = write(tmp_path, _DEFAULT_TEXT + "\n[x]\ny = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(FleetFileError, match="nested too deeply"):
        load(deep)
    big = write(tmp_path, _DEFAULT_TEXT + "\n# " + "x" * 1_100_000 + "\n", "big.toml")
    with pytest.raises(FleetFileError, match="over 1,000,000 bytes"):
        load(big)
    far = write(tmp_path, _DEFAULT_TEXT.replace("[50.0, 50.0]", "[1e300, 50.0]"), "far.toml")
    with pytest.raises(FleetFileError, match=r"mission\.boundary: coordinates must lie within"):
        load(far)
    seed = write(tmp_path, _DEFAULT_TEXT.replace("seed = 1", "seed = -1"), "seed.toml")
    with pytest.raises(FleetFileError, match=r"world\.seed"):
        load(seed)
    rate = write(
        tmp_path, _DEFAULT_TEXT.replace("setpoint_rate_hz = 20.0", "setpoint_rate_hz = 1e-300"), "r.toml"
    )
    with pytest.raises(FleetFileError, match=r"mission\.setpoint_rate_hz: must lie in 1\.\.100 Hz"):
        load(rate)
