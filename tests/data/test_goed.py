"""GOED construction (MODEL.md §8.6) on zara01/zara02, checked against independent recomputations."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from idc.data.ethucy import read_scene
from idc.data.goed import (
    EPISODE_STRIDE,
    FEATURE_COLUMNS,
    GOED_COLUMNS,
    SCENE_CODES,
    box_boundary,
    build_goed,
    fit_walkable_box,
    goed_summary,
    plot_goed_frame,
    split_by_pedestrian,
)

DT = 0.4


@pytest.fixture(scope="module")
def zara(data_source):
    out = {}
    for scene in ("zara01", "zara02"):
        tracks = read_scene(data_source, scene, DT)
        box = fit_walkable_box(tracks)
        out[scene] = (tracks, box, build_goed(tracks, scene, DT, box_boundary(box)))
    return out


def _kept(tracks, min_frames=8, min_disp=2.0):
    g = tracks.sort_values("frame").groupby("ped")
    first, last, n = g[["x", "y"]].first(), g[["x", "y"]].last(), g.size()
    disp = np.hypot(last["x"] - first["x"], last["y"] - first["y"])
    return n[(n >= min_frames) & (disp >= min_disp)]


@pytest.mark.parametrize("scene", ["zara01", "zara02"])
def test_counts_and_ids(zara, scene):
    tracks, _, df = zara[scene]
    kept = _kept(tracks)
    assert list(df.columns) == list(GOED_COLUMNS)
    assert sorted(df["ped"].unique()) == sorted(kept.index)
    assert len(df) == int((kept - 1).sum())  # the last frame of each track is dropped
    sizes = df.groupby("ped")["step"].agg(["min", "max", "size"])
    assert (sizes["min"] == 0).all() and (sizes["max"] == sizes["size"] - 1).all()
    assert (df["episode"] == SCENE_CODES[scene] * EPISODE_STRIDE + df["ped"]).all()
    assert (df["scene"] == scene).all() and (df["split"] == "train").all()
    np.testing.assert_allclose(df["t"], df["frame"] / 10 * DT)
    assert np.isfinite(df[list(FEATURE_COLUMNS) + ["action_vx", "action_vy"]].to_numpy()).all()


def test_known_counts(zara):
    """zara01 keeps all 148 pedestrians (every track ≥ 10 rows, ≥ 2 m); zara02 keeps 201 of 204."""
    assert (zara["zara01"][2]["ped"].nunique(), len(zara["zara01"][2])) == (148, 5153 - 148)
    assert zara["zara02"][2]["ped"].nunique() == 201 and len(zara["zara02"][2]) == 9459


def test_goal_is_last_position_and_actions_follow_positions(zara):
    tracks, _, df = zara["zara01"]
    last = tracks.sort_values("frame").groupby("ped")[["x", "y"]].last()
    np.testing.assert_array_equal(df[["goal_x", "goal_y"]].to_numpy(), last.loc[df["ped"]].to_numpy())
    nxt = tracks.set_index(["ped", "frame"]).loc[list(zip(df["ped"], df["frame"] + 10)), ["x", "y"]]
    np.testing.assert_allclose(df[["x", "y"]].to_numpy() + DT * df[["action_vx", "action_vy"]].to_numpy(),
                               nxt.to_numpy(), atol=1e-12)
    final = df.groupby("ped").tail(1)
    reached = final[["x", "y"]].to_numpy() + DT * final[["action_vx", "action_vy"]].to_numpy()
    np.testing.assert_allclose(reached, final[["goal_x", "goal_y"]].to_numpy(), atol=1e-12)


def _velocity(tracks, ped, frame):
    """Reference differencing rule, one pedestrian at a time: backward, forward at the first row."""
    tr = tracks[tracks["ped"] == ped].set_index("frame")[["x", "y"]]
    if len(tr) == 1:
        return np.zeros(2)
    if frame == tr.index[0]:
        return (tr.loc[frame + 10].to_numpy() - tr.loc[frame].to_numpy()) / DT
    return (tr.loc[frame].to_numpy() - tr.loc[frame - 10].to_numpy()) / DT


def test_features_against_brute_force(zara):
    tracks, box, df = zara["zara02"]
    rows = df.sample(60, random_state=0)
    for _, r in rows.iterrows():
        f = r[list(FEATURE_COLUMNS)].to_numpy(float)
        p = np.array([r["x"], r["y"]])
        np.testing.assert_allclose(f[:2], [r["goal_x"] - p[0], r["goal_y"] - p[1]])
        np.testing.assert_allclose(f[2:6], [box[2] - p[0], p[0] - box[0], box[3] - p[1], p[1] - box[1]])
        np.testing.assert_allclose(f[22:], _velocity(tracks, r["ped"], r["frame"]))
        now = tracks[(tracks["frame"] == r["frame"]) & (tracks["ped"] != r["ped"])].copy()
        now["d"] = np.hypot(now["x"] - p[0], now["y"] - p[1])
        now = now.sort_values(["d", "ped"]).head(4)
        want = [[q.x - p[0], q.y - p[1], *_velocity(tracks, q.ped, q.frame)] for q in now.itertuples()]
        want += [[7.07, 7.07, 0.0, 0.0]] * (4 - len(want))
        np.testing.assert_allclose(f[6:22], np.ravel(want), atol=1e-12)


def test_filters_and_single_row_neighbour():
    rows = [(f * 10, 1, 0.5 * f, 0.0) for f in range(8)]            # 8 rows, 3.5 m: kept
    rows += [(f * 10, 2, 0.5 * f, 1.0) for f in range(7)]           # 7 rows: too short
    rows += [(f * 10, 3, 0.1 * f, 2.0) for f in range(10)]          # 0.9 m: too little displacement
    rows += [(30, 4, 1.0, -1.0)]                                     # a single row: neighbour only
    tracks = pd.DataFrame(rows, columns=["frame", "ped", "x", "y"]).sort_values(["frame", "ped"])
    df = build_goed(tracks, "toy", DT, box_boundary((-1, -2, 5, 3)), scene_code=99)
    assert df["ped"].unique().tolist() == [1] and len(df) == 7
    r = df[df["frame"] == 30].iloc[0]
    f = r[list(FEATURE_COLUMNS)].to_numpy(float)
    # at frame 30 ped 1 is at (1.5, 0): ped 2 at 1 m, ped 4 (single row, so v = 0) at 1.118 m, ped 3 at 2.33 m
    np.testing.assert_allclose(f[6:10], [0.0, 1.0, 1.25, 0.0])
    np.testing.assert_allclose(f[10:14], [-0.5, -1.0, 0.0, 0.0])
    np.testing.assert_allclose(f[14:18], [-1.2, 2.0, 0.25, 0.0])
    np.testing.assert_allclose(f[18:22], [7.07, 7.07, 0, 0])
    assert df["episode"].iloc[0] == 99 * EPISODE_STRIDE + 1
    with pytest.raises(ValueError, match="scene_code"):
        build_goed(tracks, "toy", DT, box_boundary((-1, -2, 5, 3)))
    with pytest.raises(ValueError, match="not contiguous"):
        build_goed(tracks[tracks["frame"] != 40], "toy", DT, box_boundary((-1, -2, 5, 3)), scene_code=99)


def test_split_deterministic_disjoint_and_unique_episodes(zara):
    both = pd.concat([zara["zara01"][2], zara["zara02"][2]], ignore_index=True)
    assert both.groupby("episode")[["scene", "ped"]].nunique().max().max() == 1
    assert both["episode"].nunique() == both[["scene", "ped"]].drop_duplicates().shape[0] == 349
    a, b = split_by_pedestrian(both, 0.2, seed=7), split_by_pedestrian(both, 0.2, seed=7)
    pd.testing.assert_series_equal(a["split"], b["split"])
    assert not a["split"].equals(split_by_pedestrian(both, 0.2, seed=8)["split"])
    per_ped = a.groupby(["scene", "ped"])["split"].nunique()
    assert (per_ped == 1).all()  # every pedestrian entirely in one split
    val = a[a["split"] == "val"][["scene", "ped"]].drop_duplicates()
    assert len(val) == round(0.2 * 349)
    assert set(a["split"]) == {"train", "val"} and (both["split"] == "train").all()  # input not modified


def test_summary_and_plot(zara, tmp_path):
    tracks, _box, df01 = zara["zara01"]
    both = split_by_pedestrian(pd.concat([df01, zara["zara02"][2]], ignore_index=True), 0.2, 0)
    s = goed_summary(both)
    json.dumps(s)
    assert s["scenes"]["zara01"]["pedestrians"] == 148 and s["total"]["rows"] == len(both)
    assert s["total"]["val_pedestrians"] == 70
    assert 0.9 < s["scenes"]["zara01"]["speed"]["median"] < 1.4  # README: 1.15 m/s
    r = df01.iloc[len(df01) // 2]
    out = plot_goed_frame(tracks, df01, "zara01", int(r["episode"]), int(r["frame"]),
                          tmp_path / "f" / "g.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="no GOED row"):
        plot_goed_frame(tracks, df01, "zara01", int(r["episode"]), -10, tmp_path / "x.png")


def test_parquet_round_trip_is_exact(zara, tmp_path):
    df = split_by_pedestrian(zara["zara01"][2], 0.2, 0)
    df.to_parquet(tmp_path / "goed.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "goed.parquet"), df)
