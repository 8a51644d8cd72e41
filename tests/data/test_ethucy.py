"""The strict ETH/UCY reader: real files against the data README, and a corpus of malformed files."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idc.data.ethucy import DEFAULT_DT, ETH_DT, SCENE_FILES, DataFormatError, read_scene, read_trajectories

# shared/data/eth_ucy/README.md, "Per-file counts and ranges"
README_TABLE = {
    # file: (rows, pedestrians, first frame, last frame, 10-frame steps, x range, y range)
    "eth/biwi_eth.txt": (5492, 360, 780, 12380, 5132, (-7.69, 14.42), (-3.17, 13.21)),
    "eth/train/biwi_eth_train.txt": (3666, 250, 780, 10230, 3416, (-6.57, 14.42), (-3.17, 13.21)),
    "eth/val/biwi_eth_val.txt": (1826, 120, 10240, 12380, 1706, (-7.69, 14.19), (-2.62, 12.67)),
    "zara01/crowds_zara01.txt": (5153, 148, 0, 9010, 5005, (-0.14, 15.48), (-0.37, 12.39)),
    "zara01/train/crowds_zara01_train.txt": (4307, 125, 0, 7100, 4182, (-0.14, 15.48), (-0.33, 12.39)),
    "zara01/val/crowds_zara01_val.txt": (846, 29, 7110, 9010, 817, (-0.13, 15.22), (-0.37, 8.95)),
    "zara02/crowds_zara02.txt": (9722, 204, 10, 10520, 9518, (-0.36, 15.56), (-0.27, 13.94)),
    "zara02/train/crowds_zara02_train.txt": (7621, 171, 10, 8410, 7450, (-0.36, 15.46), (-0.27, 13.94)),
    "zara02/val/crowds_zara02_val.txt": (2101, 47, 8420, 10520, 2054, (-0.25, 15.56), (-0.07, 10.11)),
}


def test_scene_files_cover_the_readme_table():
    assert sorted(SCENE_FILES.values()) == sorted(README_TABLE)
    assert DEFAULT_DT["zara01"] == DEFAULT_DT["zara02_val"] == 0.4
    assert DEFAULT_DT["eth"] == DEFAULT_DT["eth_train"] == pytest.approx(0.6667, abs=1e-4) == ETH_DT


@pytest.mark.parametrize("scene", list(SCENE_FILES))
def test_real_file_matches_readme(data_source, scene):
    rows, peds, f0, f1, steps, xr, yr = README_TABLE[SCENE_FILES[scene]]
    df = read_scene(data_source, scene)
    assert list(df.columns) == ["frame", "ped", "x", "y", "t"]
    assert [str(t) for t in df.dtypes] == ["int64", "int64", "float64", "float64", "float64"]
    assert len(df) == rows and df["ped"].nunique() == peds
    assert (df["frame"].iloc[0], df["frame"].iloc[-1]) == (f0, f1)
    assert len(df) - df["ped"].nunique() == steps  # contiguous tracks: rows − pedestrians steps
    assert (round(df["x"].min(), 2), round(df["x"].max(), 2)) == xr
    assert (round(df["y"].min(), 2), round(df["y"].max(), 2)) == yr
    assert df.attrs["frame_step"] == 10
    np.testing.assert_allclose(df["t"], df["frame"] / 10 * DEFAULT_DT[scene])


@pytest.mark.parametrize("name", ["eth", "zara01", "zara02"])
def test_train_then_val_is_the_full_file(data_source, name):
    full = read_scene(data_source, name)
    parts = pd.concat([read_scene(data_source, f"{name}_train"), read_scene(data_source, f"{name}_val")],
                      ignore_index=True)
    pd.testing.assert_frame_equal(full, parts)


@pytest.mark.parametrize("scene,median", [("eth", 1.47), ("zara01", 1.15), ("zara02", 1.01)])
def test_walking_speed_with_default_dt(data_source, scene, median):
    """README: median step speed 1.47 m/s for eth at 0.667 s per step, zara01 1.15, zara02 1.01."""
    df = read_scene(data_source, scene).sort_values(["ped", "frame"])
    same = df["ped"].to_numpy()[1:] == df["ped"].to_numpy()[:-1]
    step = np.hypot(np.diff(df["x"]), np.diff(df["y"]))[same]
    assert np.median(step) / DEFAULT_DT[scene] == pytest.approx(median, abs=0.01)


GOOD = ("0.0\t1.0\t1.0\t2.0\n0.0\t2.0\t5.0\t5.0\n10.0\t1.0\t1.5\t2.0\n10.0\t2.0\t5.5\t5.0\n"
        "20.0\t1.0\t2.0\t2.0\n")

# name, file content, line, fragment of the message
MALFORMED = [
    ("non_numeric", GOOD.replace("5.5", "abc"), 4, "field 3 'abc' is not a number"),
    ("nan", GOOD.replace("1.5", "nan"), 3, "field 3 'nan' is not finite"),
    ("inf", GOOD.replace("2.0\t2.0\n", "2.0\t-inf\n"), 5, "field 4 '-inf' is not finite"),
    ("three_columns", GOOD.replace("10.0\t2.0\t5.5\t5.0", "10.0\t2.0\t5.5"), 4, "expected 4 fields"),
    ("five_columns", GOOD.replace("0.0\t2.0\t5.0\t5.0", "0.0\t2.0\t5.0\t5.0\t1"), 2, "found 5"),
    ("blank_line", GOOD.replace("10.0\t1.0", "\n10.0\t1.0", 1), 3, "blank line"),
    ("duplicate", GOOD + "20.0\t1.0\t2.1\t2.0\n", 6,
     "duplicate (frame 20, pedestrian 1), first seen on line 5"),
    ("gap", GOOD + "40.0\t1.0\t3.0\t2.0\n", 6, "gap in track of pedestrian 1: frame 20 (line 5) to 40"),
    ("unsorted", GOOD.replace("10.0\t2.0\t5.5", "30.0\t2.0\t5.5"), 5,
     "frames not sorted: frame 20 after frame 30"),
    ("empty", "", 1, "file is empty"),
    ("whitespace_only", " \n\t\n", 1, "file is empty"),
    ("irregular_step", GOOD.replace("20.0\t1.0", "15.0\t1.0"), 5,
     "irregular frame step: frame 15 is off the 10-frame grid starting at frame 0"),
    ("fractional_frame", GOOD.replace("20.0\t1.0", "20.5\t1.0"), 5, "frame id '20.5' is not an integer"),
    ("fractional_ped", GOOD.replace("0.0\t2.0\t5.0", "0.0\t2.5\t5.0"), 2,
     "pedestrian id '2.5' is not an integer"),
    ("non_ascii", GOOD.replace("5.5", "5\u00b75"), 4, "non-ASCII byte"),
]


@pytest.mark.parametrize("name,text,line,fragment", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_gives_one_line_error(tmp_path, name, text, line, fragment):
    path = tmp_path / f"{name}.txt"
    path.write_bytes(text.encode("utf-8"))
    with pytest.raises(DataFormatError) as err:
        read_trajectories(path, 0.4)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{name}.txt:{line}: "), msg
    assert fragment in msg, msg
    assert isinstance(err.value, ValueError) and err.value.line == line and err.value.path == path


def test_good_corpus_file_and_equivalent_spellings(tmp_path):
    a = tmp_path / "tabs.txt"
    a.write_text(GOOD)
    b = tmp_path / "spaces.txt"  # spaces, integer ids, CRLF, no final newline
    b.write_bytes("\r\n".join("  ".join(str(int(float(v))) if i < 2 else v for i, v in enumerate(ln.split()))
                              for ln in GOOD.splitlines()).encode())
    da, db = read_trajectories(a, 0.4), read_trajectories(b, 0.4)
    pd.testing.assert_frame_equal(da, db)
    assert da["frame"].tolist() == [0, 0, 10, 10, 20] and da["ped"].tolist() == [1, 2, 1, 2, 1]
    np.testing.assert_allclose(da["t"], [0, 0, 0.4, 0.4, 0.8])


def test_bad_dt_and_missing_file(tmp_path):
    (tmp_path / "ok.txt").write_text(GOOD)
    with pytest.raises(ValueError, match="dt"):
        read_trajectories(tmp_path / "ok.txt", 0.0)
    with pytest.raises(FileNotFoundError):
        read_trajectories(tmp_path / "absent.txt", 0.4)
    with pytest.raises(ValueError, match="unknown scene"):
        read_scene(tmp_path, "hotel")


@st.composite
def track_sets(draw):
    """Random valid files: contiguous tracks on a common step, rows sorted by frame, every step within the
    reader's speed bound (at most 4 m per axis in a 0.4 s step: 14.1 m/s)."""
    step = draw(st.sampled_from([1, 6, 10]))
    n = draw(st.integers(1, 6))
    rows = []
    for ped in range(1, n + 1):
        start, length = draw(st.integers(0, 20)), draw(st.integers(2, 8))
        x, y = draw(st.floats(-50, 50)), draw(st.floats(-50, 50))
        for k in range(length):
            rows.append(((start + k) * step, ped, x, y))
            x, y = x + draw(st.floats(-4, 4)), y + draw(st.floats(-4, 4))
    rows.sort(key=lambda r: (r[0], r[1]))
    return step, rows


@settings(max_examples=40, deadline=None)
@given(track_sets())
def test_property_round_trip(tmp_path_factory, data):
    step, rows = data
    path = tmp_path_factory.mktemp("rt") / "rt.txt"
    path.write_text("".join(f"{f}.0\t{p}.0\t{x!r}\t{y!r}\n" for f, p, x, y in rows))
    df = read_trajectories(path, 0.4)
    assert df[["frame", "ped"]].to_numpy().tolist() == [[f, p] for f, p, _, _ in rows]
    np.testing.assert_array_equal(df[["x", "y"]].to_numpy(), [[x, y] for _, _, x, y in rows])
    assert df.attrs["frame_step"] == step


def test_obsmat_8_columns_read_like_the_4_column_file(tmp_path):
    """obsmat.txt (frame ped x z y vx vz vy, rows grouped by pedestrian) gives the same tracks."""
    rows = [ln.split() for ln in GOOD.splitlines()]
    by_ped = sorted(rows, key=lambda r: float(r[1]))  # obsmat's order: pedestrian by pedestrian
    obs = tmp_path / "obsmat.txt"
    obs.write_text("".join(f"  {f}  {p}  {x}  0.0  {y}  0.1  0.0  -0.2\n" for f, p, x, y in by_ped))
    four = tmp_path / "four.txt"
    four.write_text(GOOD)
    a, b = read_trajectories(obs, 0.4), read_trajectories(four, 0.4)
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True))
    bad = tmp_path / "obs_bad.txt"  # a 4-field line in an 8-column file: its file line is named
    bad.write_text(obs.read_text() + "30.0 1.0 2.5 2.0\n")
    with pytest.raises(DataFormatError, match=r"obs_bad.txt:6: expected 8 fields"):
        read_trajectories(bad, 0.4)
    gap = tmp_path / "obs_gap.txt"  # pedestrian 1 jumps from frame 10 to 30: line 3 of the file
    gap.write_text(obs.read_text().replace("  20.0  1.0", "  30.0  1.0"))
    with pytest.raises(DataFormatError, match=r"obs_gap.txt:3: gap in track of pedestrian 1"):
        read_trajectories(gap, 0.4)
