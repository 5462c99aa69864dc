"""Target sets: the built-in shapes, the CSV format and its error messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covernet.errors import TargetError
from covernet.targets import BUILTIN_SHAPES, UNIFORM_RADIUS, Targets, builtin, load_csv, write_csv


@pytest.mark.parametrize("shape", BUILTIN_SHAPES)
def test_builtin_shape(shape: str) -> None:
    t = builtin(shape)
    assert len(t) == 500
    assert t.positions.shape == (500, 3)
    assert t.intensity.shape == (500,)
    assert (t.intensity > 0).all() and (t.intensity <= 1).all()
    assert np.isfinite(t.positions).all()
    assert (t.positions[:, 2] == 0.0).all()
    # shape coordinates lie in [-0.75, 0.75] times the scale, the uniform disc's within its radius
    if shape == "uniform":
        assert np.hypot(*t.positions[:, :2].T).max() <= UNIFORM_RADIUS * 50.0
    else:
        assert np.abs(t.positions[:, :2]).max() <= 0.75 * 50.0
    assert t.name == shape


@pytest.mark.parametrize("shape", BUILTIN_SHAPES)
def test_builtin_is_deterministic_per_seed(shape: str) -> None:
    a = builtin(shape, seed=7)
    b = builtin(shape, seed=7)
    c = builtin(shape, seed=8)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    assert not np.array_equal(a.positions, c.positions)
    if shape != "uniform":  # intensity 1 everywhere
        assert not np.array_equal(a.intensity, c.intensity)


@pytest.mark.parametrize("shape", BUILTIN_SHAPES)
def test_builtin_placement(shape: str) -> None:
    base = builtin(shape, seed=3)
    moved = builtin(shape, seed=3, centre_xy=(100.0, -20.0), scale_m=10.0, ground_z_m=2.5)
    np.testing.assert_allclose(moved.positions[:, :2], [100.0, -20.0] + base.positions[:, :2] / 5.0)
    assert (moved.positions[:, 2] == 2.5).all()
    np.testing.assert_array_equal(moved.intensity, base.intensity)


@pytest.mark.parametrize("count", [1, 7, 1000])
@pytest.mark.parametrize("shape", BUILTIN_SHAPES)
def test_builtin_count(shape: str, count: int) -> None:
    assert len(builtin(shape, count=count)) == count


def test_builtin_rejects_unknown_shape_and_zero_count() -> None:
    with pytest.raises(TargetError, match="unknown target shape"):
        builtin("hexagon")
    with pytest.raises(TargetError):
        builtin("ellipse", count=0)


def test_the_uniform_shape_has_one_intensity_and_fills_its_disc_evenly() -> None:
    t = builtin("uniform", count=20000, seed=2, scale_m=100.0)
    assert (t.intensity == 1.0).all()
    r = np.hypot(*t.positions[:, :2].T) / (UNIFORM_RADIUS * 100.0)
    inner = np.count_nonzero(r <= np.sqrt(0.5)) / len(r)  # half the disc's area
    assert abs(inner - 0.5) < 0.02


def test_targets_validation() -> None:
    with pytest.raises(TargetError):
        Targets(np.zeros((0, 3)), np.zeros(0))
    with pytest.raises(TargetError):
        Targets(np.zeros((2, 2)), np.ones(2))
    with pytest.raises(TargetError):
        Targets(np.zeros((2, 3)), np.ones(3))
    with pytest.raises(TargetError):
        Targets(np.zeros((2, 3)), np.array([1.0, 0.0]))
    with pytest.raises(TargetError):
        Targets(np.zeros((2, 3)), np.array([1.0, 1.5]))
    with pytest.raises(TargetError):
        Targets(np.array([[0.0, 0, 0], [np.nan, 0, 0]]), np.ones(2))
    t = Targets([[1, 2, 3]], [1])
    assert t.positions.dtype == float and t.intensity.dtype == float


@pytest.mark.parametrize("shape", BUILTIN_SHAPES)
def test_csv_round_trip_is_exact(tmp_path: Path, shape: str) -> None:
    t = builtin(shape, seed=11, centre_xy=(12.3456789, -9.87654321), ground_z_m=1.0 / 3.0)
    path = tmp_path / f"{shape}.csv"
    write_csv(t, path)
    back = load_csv(path)
    np.testing.assert_array_equal(back.positions, t.positions)
    np.testing.assert_array_equal(back.intensity, t.intensity)
    assert back.name == str(path)
    assert path.read_text().splitlines()[0] == "x,y,z,intensity"


def test_csv_tolerates_blank_lines_spaces_case_and_bom(tmp_path: Path) -> None:
    path = tmp_path / "ok.csv"
    path.write_text("\ufeffX, Y ,z,Intensity\n1,2,3,0.5\n\n 4 , 5 , 6 , 1\n", encoding="utf-8")
    t = load_csv(path)
    np.testing.assert_array_equal(t.positions, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(t.intensity, [0.5, 1.0])


GOOD = "x,y,z,intensity\n1,2,0,0.5\n"


@pytest.mark.parametrize(
    "text,line,what",
    [
        ("x,y,intensity\n1,2,0.5\n", 1, "header"),
        ("a,b,c,d\n1,2,0,0.5\n", 1, "header"),
        (GOOD + "1,2,0\n", 3, "4 fields"),
        (GOOD + "1,2,0,0.5,9\n", 3, "4 fields"),
        (GOOD + "1,2,0,0.5\n1,two,0,0.5\n", 4, "not a number"),
        (GOOD + "1,,0,0.5\n", 3, "not a number"),
        (GOOD + "nan,2,0,0.5\n", 3, "finite"),
        (GOOD + "1,2,inf,0.5\n", 3, "finite"),
        (GOOD + "1,2,0,nan\n", 3, "finite"),
        (GOOD + "1,2,0,0\n", 3, "intensity"),
        (GOOD + "1,2,0,1.5\n", 3, "intensity"),
        (GOOD + "1,2,0,-0.2\n", 3, "intensity"),
        (GOOD + "\n\n1,2,0,2\n", 5, "intensity"),  # blank lines still count
    ],
    ids=[
        "short-header",
        "wrong-header",
        "three-fields",
        "five-fields",
        "non-number",
        "empty-field",
        "nan",
        "inf",
        "nan-intensity",
        "intensity-0",
        "intensity-1.5",
        "negative-intensity",
        "after-blank-lines",
    ],
)
def test_bad_csv_names_file_and_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(TargetError) as info:
        load_csv(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f"line {line}:" in msg
    assert what in msg


def test_empty_csv(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    path.write_text("")
    with pytest.raises(TargetError, match="empty") as info:
        load_csv(path)
    assert str(path) in str(info.value)


def test_header_only_csv(tmp_path: Path) -> None:
    path = tmp_path / "header.csv"
    path.write_text("x,y,z,intensity\n\n")
    with pytest.raises(TargetError, match="no targets") as info:
        load_csv(path)
    assert str(path) in str(info.value)


def test_missing_csv(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.csv"
    with pytest.raises(TargetError, match="cannot read") as info:
        load_csv(path)
    assert str(path) in str(info.value)


def test_directory_is_not_a_csv(tmp_path: Path) -> None:
    with pytest.raises(TargetError):
        load_csv(tmp_path)


def test_binary_csv(tmp_path: Path) -> None:
    path = tmp_path / "binary.csv"
    path.write_bytes(b"x,y,z,intensity\n\xff\xfe\x00\x01,2,3,4\n")
    with pytest.raises(TargetError, match="UTF-8"):
        load_csv(path)
