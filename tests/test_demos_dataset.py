"""DemonstrationSet: construction, validation, CSV/NPZ round trips, bad files, planar embedding."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from softprio import DemonstrationError, InputError
from softprio.demos import (
    DEFAULT_DT,
    MIN_SAMPLES,
    DemonstrationSet,
    load,
    load_demonstrations,
    save,
    synthesize_demonstrations,
)


def _arc(n: int, d: int = 3) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    cols = [0.5 + 0.2 * np.cos(np.pi * s), 0.2 * np.sin(np.pi * s), 0.4 + 0.1 * s]
    return np.column_stack(cols[:d])


@pytest.fixture
def demos() -> DemonstrationSet:
    return synthesize_demonstrations(_arc(120), n_demos=3, seed=3)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------------------------- construction
def test_from_arrays_lengths_dims_default_times() -> None:
    a, b = _arc(20), _arc(35)
    ds = DemonstrationSet.from_arrays([a, b])
    assert len(ds) == 2 and ds.dim == 3 and ds.lengths == (20, 35)
    assert ds.ids == ("0", "1")
    np.testing.assert_array_equal(ds.times[1], DEFAULT_DT * np.arange(35))
    assert [p.shape for p in ds] == [(20, 3), (35, 3)]
    np.testing.assert_array_equal(ds[1], b)
    with pytest.raises(ValueError):
        ds.positions[0][0, 0] = 1.0  # read-only


def test_from_arrays_copies_input() -> None:
    a = _arc(10)
    ds = DemonstrationSet.from_arrays([a, a.copy()])
    a[0, 0] = 99.0
    assert ds[0][0, 0] != 99.0


def test_resampled_phase_normalises_different_speeds() -> None:
    """The same path taught at two speeds (and sample counts) resamples to the same phase-indexed samples."""
    slow_t = np.linspace(0.0, 4.0, 401)
    fast_t = np.linspace(1.0, 2.0, 51)  # starts at t=1 s: phase is relative to each demonstration's start
    path = lambda u: np.column_stack([u, u**2, np.sin(u)])  # noqa: E731
    ds = DemonstrationSet.from_arrays([path(slow_t / 4.0), path(fast_t - 1.0)], times=[slow_t, fast_t])
    stack = ds.resampled(30)
    assert stack.shape == (2, 30, 3)
    np.testing.assert_allclose(stack[0], stack[1], atol=2e-4)  # linear interpolation error of u**2
    np.testing.assert_allclose(stack[:, 0], np.zeros((2, 3)), atol=1e-15)
    np.testing.assert_allclose(stack[:, -1], path(np.array([1.0]))[[0, 0]], atol=1e-15)


@pytest.mark.parametrize(
    ("arrays", "times", "match"),
    [
        ([_arc(10)], None, r"<arrays>: need at least 2 demonstrations, got 1"),
        ([], None, r"need at least 2 demonstrations, got 0"),
        ([_arc(10), _arc(3)], None, rf"demonstration 1 \(id '1'\): has 3 samples, need at least {MIN_SAMPLES}"),
        ([_arc(10), _arc(10, d=2)], None, r"demonstration 1 \(id '1'\): has dimension 2 but demonstration 0"),
        ([_arc(10), np.zeros((10, 4))], None, r"demonstration 1 .*shape \(T, 2\) or \(T, 3\), got shape \(10, 4\)"),
        ([_arc(10), np.zeros(10)], None, r"shape \(T, 2\) or \(T, 3\), got shape \(10,\)"),
        ([_arc(10), np.where(np.arange(30).reshape(10, 3) == 13, np.nan, 0.0)], None, r"non-finite .* sample 4"),
        ([_arc(10), _arc(10)], [None, np.arange(9.0)], r"demonstration 1 .*times must have shape \(10,\)"),
        (
            [_arc(6), _arc(6)],
            [np.array([0, 1, 2, 2, 3, 4.0]), None],
            r"demonstration 0 .*strictly increasing.* sample 3",
        ),
        ([_arc(6), _arc(6)], [np.array([0, 1, 2, np.inf, 3, 4.0]), None], r"non-finite time inf at sample 3"),
        ([_arc(6), [["a", "b", "c"]] * 6], None, r"demonstration 1 .*positions are not numeric"),
    ],
)
def test_from_arrays_rejects_bad_data(arrays: list, times: list | None, match: str) -> None:
    with pytest.raises(DemonstrationError, match=match):
        DemonstrationSet.from_arrays(arrays, times)


def test_single_array_and_duplicate_ids_rejected() -> None:
    with pytest.raises(DemonstrationError, match=r"one array of shape \(10, 3\); pass a list"):
        DemonstrationSet.from_arrays(_arc(10))  # type: ignore[arg-type]
    with pytest.raises(DemonstrationError, match=r"id already used by demonstration 0"):
        DemonstrationSet.from_arrays([_arc(10), _arc(10)], ids=["a", "a"])


def test_demonstration_error_is_value_error() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        DemonstrationSet.from_arrays([_arc(10)])


# ------------------------------------------------------------------------------------------------- round trips
def test_csv_single_file_round_trip_exact(tmp_path: Path, demos: DemonstrationSet) -> None:
    path = demos.save(tmp_path / "demos.csv")
    assert path.read_text().splitlines()[0] == "demo,t,x,y,z"
    back = DemonstrationSet.load(path)
    assert back == demos  # exact: ids, positions and times bit for bit
    assert back.sources == (str(path),) * 3


def test_csv_directory_round_trip_exact(tmp_path: Path) -> None:
    ds = synthesize_demonstrations(_arc(40), n_demos=12, seed=1)  # 12 files: natural order 2 before 10
    save(ds, tmp_path / "dir")
    assert sorted(f.name for f in (tmp_path / "dir").iterdir())[:3] == ["0.csv", "1.csv", "10.csv"]
    back = load(tmp_path / "dir")
    assert back == ds


def test_npz_round_trip_exact(tmp_path: Path, demos: DemonstrationSet) -> None:
    back = load_demonstrations(demos.save(tmp_path / "demos.npz"))
    assert back == demos


@settings(max_examples=20, deadline=None)
@given(
    data=st.lists(
        arrays(np.float64, st.tuples(st.integers(5, 12), st.just(3)), elements=st.floats(-1e6, 1e6, width=64)),
        min_size=2,
        max_size=4,
    )
)
def test_round_trip_is_exact_for_any_finite_floats(data: list[np.ndarray]) -> None:
    ds = DemonstrationSet.from_arrays(data)
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("a.csv", "a.npz", "dir"):
            assert load(save(ds, Path(tmp) / name)) == ds


def test_planar_round_trip_and_id_labels(tmp_path: Path) -> None:
    ds = DemonstrationSet.from_arrays([_arc(8, 2), _arc(11, 2)], ids=["left", "right"])
    for name in ("p.csv", "p.npz", "pdir"):
        back = load(save(ds, tmp_path / name))
        assert back == ds and back.dim == 2


def test_csv_user_file_column_order_case_no_time(tmp_path: Path) -> None:
    text = "Y , x,DEMO\n" + "".join(f"{0.1 * k},{0.2 * k},{lbl}\n" for lbl in ("b", "a") for k in range(6))
    ds = load(_write(tmp_path / "user.csv", text))
    assert ds.ids == ("b", "a") and ds.dim == 2 and ds.lengths == (6, 6)
    np.testing.assert_allclose(ds[0][:, 0], 0.2 * np.arange(6))  # x column, whatever its position
    np.testing.assert_allclose(ds[0][:, 1], 0.1 * np.arange(6))
    np.testing.assert_allclose(ds.times[0], DEFAULT_DT * np.arange(6))


def test_directory_of_single_demo_files(tmp_path: Path) -> None:
    for name, n in (("demo10", 7), ("demo2", 9)):
        body = "".join(f"{0.5 * k},{k},{-k},{2 * k}\n" for k in range(n))
        _write(tmp_path / f"{name}.csv", "t,x,y,z\n" + body)
    ds = load(tmp_path)
    assert ds.ids == ("demo2", "demo10") and ds.lengths == (9, 7)
    np.testing.assert_array_equal(ds.times[0], 0.5 * np.arange(9))


# ---------------------------------------------------------------------------------------------------- bad files
GOOD_ROWS = "".join(f"{0.01 * k},{k},{k},{k}\n" for k in range(6))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"bad\.csv: empty file; expected a header row"),
        ("t,x,y,z\n", r"bad\.csv: has a header but no samples"),
        ("0,1,2,3\n" + GOOD_ROWS, r"bad\.csv: line 1: a header row naming the columns is required"),
        ("t,x,z\n" + GOOD_ROWS, r"bad\.csv: line 1: missing column\(s\) 'y'"),
        ("t,x,y,zz\n" + GOOD_ROWS, r"bad\.csv: line 1: unknown column 'zz' .*did you mean 'z'\?"),
        ("t,x,y,x\n" + GOOD_ROWS, r"line 1: column 'x' appears twice"),
        (
            "t,x,y,z\n" + GOOD_ROWS + "0.9,1,oops,3\n",
            r"bad\.csv: line 8 \(demonstration 'bad'\), column 'y': 'oops' is not",
        ),
        (
            "t,x,y,z\n" + GOOD_ROWS + "0.9,1,nan,3\n",
            r"line 8 \(demonstration 'bad'\), column 'y': non-finite value 'nan'",
        ),
        ("t,x,y,z\n" + GOOD_ROWS + "0.9,1,3\n", r"bad\.csv: line 8: expected 4 cells \(t, x, y, z\), got 3"),
        ("t,x,y,z\n" + GOOD_ROWS, r"bad\.csv: need at least 2 demonstrations, got 1"),
        (
            "demo,t,x,y,z\n" + "".join(f"a,{k},0,0,0\nb,{k},0,0,0\n" for k in range(6)) + "c,0,0,0,0\n",
            r"bad\.csv: demonstration 2 \(id 'c'\): has 1 samples, need at least 5",
        ),
        (
            "demo,t,x,y,z\n" + "".join(f"a,{k},0,0,0\nb,{k % 3},0,0,0\n" for k in range(6)),
            r"bad\.csv: demonstration 1 \(id 'b'\): times must be strictly increasing, but t=0.0 at line 9",
        ),
        ("demo,t,x,y,z\n , 0,0,0,0\n", r"bad\.csv: line 2: empty 'demo' cell"),
    ],
)
def test_bad_csv_files(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(DemonstrationError, match=match):
        load(_write(tmp_path / "bad.csv", text))


def test_mixed_dimensions_across_files(tmp_path: Path) -> None:
    _write(tmp_path / "a.csv", "t,x,y,z\n" + GOOD_ROWS)
    _write(tmp_path / "b.csv", "t,x,y\n" + "".join(f"{k},{k},{k}\n" for k in range(6)))
    with pytest.raises(DemonstrationError, match=r"b\.csv: demonstration 1 \(id 'b'\): has dimension 2 but"):
        load(tmp_path)


def test_bad_paths(tmp_path: Path) -> None:
    with pytest.raises(DemonstrationError, match=r"missing\.csv: no such file"):
        load(tmp_path / "missing.csv")
    with pytest.raises(DemonstrationError, match=r"unsupported file type '\.txt'"):
        load(_write(tmp_path / "d.txt", "t,x,y\n"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(DemonstrationError, match=r"empty: directory holds no \.csv files"):
        load(tmp_path / "empty")


def test_bad_npz_files(tmp_path: Path) -> None:
    with pytest.raises(DemonstrationError, match=r"junk\.npz is not a readable NPZ archive"):
        load(_write(tmp_path / "junk.npz", "not a zip"))
    np.savez(tmp_path / "keys.npz", positions_0=_arc(6), positions_1=_arc(6), extra=np.zeros(3))
    with pytest.raises(DemonstrationError, match=r"keys\.npz: unknown array\(s\) 'extra'"):
        load(tmp_path / "keys.npz")
    np.savez(tmp_path / "gap.npz", positions_0=_arc(6), positions_2=_arc(6))
    with pytest.raises(DemonstrationError, match=r"gap\.npz: demonstrations must be numbered 0\.\.n-1"):
        load(tmp_path / "gap.npz")
    bad = _arc(6)
    bad[2, 1] = np.inf
    np.savez(tmp_path / "inf.npz", positions_0=_arc(6), positions_1=bad, ids=np.array(["a", "b"]))
    with pytest.raises(DemonstrationError, match=r"inf\.npz: demonstration 1 \(id 'b'\): non-finite .* sample 2"):
        load(tmp_path / "inf.npz")
    np.savez(tmp_path / "obj.npz", positions_0=np.array([None, 1.0], dtype=object), positions_1=_arc(6))
    pickled = r"obj\.npz is not a readable NPZ archive .truncated, corrupt, or holding pickled"
    with pytest.raises(DemonstrationError, match=pickled):
        load(tmp_path / "obj.npz")


def test_save_rejects_bad_targets(tmp_path: Path, demos: DemonstrationSet) -> None:
    with pytest.raises(InputError, match=r"use a \.csv or \.npz suffix"):
        demos.save(tmp_path / "x.json")
    odd = DemonstrationSet.from_arrays([_arc(6), _arc(6)], ids=["a b", "c/d"])
    with pytest.raises(InputError, match=r"cannot be file names"):
        odd.save(tmp_path / "dir")
    (tmp_path / "stale").mkdir()
    _write(tmp_path / "stale" / "old.csv", "t,x,y\n")
    with pytest.raises(InputError, match=r"already holds other \.csv files \['old\.csv'\]"):
        demos.save(tmp_path / "stale")
    assert load(odd.save(tmp_path / "ok.csv")) == odd  # any id is fine in a single CSV


# --------------------------------------------------------------------------------------------- planar embedding
def _plane_transform() -> np.ndarray:
    """A tilted plane: rotation about x by 30 deg and about z by 45 deg, origin (0.4, -0.1, 0.6) m."""
    a, b = np.deg2rad(30.0), np.deg2rad(45.0)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = rz @ rx
    T[:3, 3] = [0.4, -0.1, 0.6]
    return T


def test_embed_planar_maps_onto_plane() -> None:
    planar = DemonstrationSet.from_arrays([_arc(15, 2), 0.5 * _arc(9, 2)], ids=["a", "b"])
    T = _plane_transform()
    world = planar.embed_planar(T)
    assert world.dim == 3 and world.ids == planar.ids and world.lengths == planar.lengths
    normal, origin = T[:3, 2], T[:3, 3]
    for p_plane, p_world, t0, t1 in zip(planar, world, planar.times, world.times, strict=True):
        np.testing.assert_allclose((p_world - origin) @ normal, 0.0, atol=1e-15)  # on the plane
        np.testing.assert_allclose((p_world - origin) @ T[:3, :2], p_plane, atol=1e-15)  # in-plane coordinates
        np.testing.assert_array_equal(t0, t1)


def test_embed_planar_errors(demos: DemonstrationSet) -> None:
    planar = DemonstrationSet.from_arrays([_arc(6, 2), _arc(6, 2)])
    with pytest.raises(DemonstrationError, match=r"needs planar \(2-D\) demonstrations, this set has dim=3"):
        demos.embed_planar(np.eye(4))
    with pytest.raises(InputError, match=r"4x4"):
        planar.embed_planar(np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InputError, match=r"orthonormal"):
        planar.embed_planar(bad)
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(InputError, match=r"last row"):
        planar.embed_planar(bad)
