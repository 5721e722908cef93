"""Dataset build from tiny synthetic walks, the importers, the reader and the augmentations."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from walkaid.cli import main
from walkaid.data.annotate import speed_rule
from walkaid.data.build import BuildOptions, build_dataset, sample_hand_labels
from walkaid.data.dataset import fingerprint, load_dataset
from walkaid.data.flip import flip_horizontal
from walkaid.data.importers import import_gonet
from walkaid.data.splits import assign_splits
from walkaid.data.walk import LabelRow, open_walk
from walkaid.data.walk_writer import write_labels
from walkaid.errors import UserError

from .helpers import write_walk

SIZE = 16


def _speeds(n, seed):
    """Walk / stop bursts so each walk has positives and unlabelled frames."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        out += [float(rng.uniform(0.5, 1.5))] * int(rng.integers(9, 15)) + [0.0] * int(rng.integers(2, 6))
    return out[:n]


def _truth(n, seed):
    return list(np.random.default_rng(seed + 100).random(n) < 0.6)


@pytest.fixture
def walks(tmp_path):
    specs = [("b0", 24), ("b1", 20), ("b1", 18), ("b2", 22), ("b3", 26)]
    return [write_walk(tmp_path / f"walk{i}", _speeds(n, i), building=b, truth=_truth(n, i), seed=i, size_px=24)
            for i, (b, n) in enumerate(specs)]


# The tiny walks move in bursts of 3-5 m: a horizon of 1 m is what they can certify.
HORIZON_M = 1.0


def _options(**kw):
    return BuildOptions(**{"size": SIZE, "hand_per_class": 3, "progress": False, "horizon_m": HORIZON_M, **kw})


def test_build_splits_by_building_with_correct_labels(walks, tmp_path):
    write_labels(walks[0], [LabelRow(1, 1 / 3, 0, "hand")])  # a real hand label is kept
    out = tmp_path / "ds"
    build_dataset(walks, out, _options())
    ds = load_dataset(out)
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["format"] == "walkaid-dataset/1" and meta["channels"] == 3 and meta["image_size"] == SIZE
    seen = {}
    for split, buildings in meta["buildings"].items():
        assert buildings, split
        for b in buildings:
            assert b not in seen, f"{b} in {seen.get(b)} and {split}"
            seen[b] = split
    assert sorted(seen) == ["b0", "b1", "b2", "b3"]
    total = 0
    for name, split in ds.splits.items():
        n = len(split)
        total += n
        assert split.images.shape == (n, SIZE, SIZE, 3) and split.images.dtype == np.uint8
        walk_ids = sorted(set(split.walk.tolist()))
        assert sum(meta["walks"][w]["frames"] for w in walk_ids) == n
        assert meta["splits"][name]["frames"] == n
        for w in walk_ids:
            rows = np.flatnonzero(split.walk == w)
            assert rows.tolist() == list(range(rows[0], rows[0] + len(rows)))  # contiguous
            assert split.frame[rows].tolist() == list(range(len(rows)))  # in frame order
            walk = open_walk(meta["walks"][w]["path"])
            assert meta["walks"][w]["split"] == name and seen[walk.meta.building] == name
            expected = speed_rule(walk.telemetry, horizon_m=HORIZON_M)
            assert split.auto_positive[rows].tolist() == expected.tolist()
            assert split.truth[rows].tolist() == walk.truth["traversable"].tolist()
            # what blocks each frame: the truth's hazard type, by its index in hazard_types; -1 when free
            assert split.hazard[rows].tolist() == np.where(walk.truth["traversable"] == 0, 0, -1).tolist()
            np.testing.assert_allclose(split.t_s[rows], walk.telemetry["t_s"], rtol=1e-6)
        # Hand labels: at most 3 per class, and sampled ones agree with the truth.
        hand = np.asarray(split.hand_label)
        assert (hand == 1).sum() == min(3, (split.truth == 1).sum())
        labelled = hand >= 0
        if name != seen["b0"]:
            assert (hand[labelled] == split.truth[labelled]).all()
        assert meta["splits"][name]["unlabelled"] == int((~split.auto_positive & (hand < 0)).sum())
    assert total == sum(len(open_walk(w)) for w in walks)
    b0 = ds.splits[seen["b0"]]
    first = np.flatnonzero(b0.walk == 0)[0]
    assert b0.hand_label[first + 1] == 0  # the labels.csv hand label
    # Images are the preprocessed frames: masked corners, bright disc inside.
    assert (ds.splits["train"].images[:, 0, 0] == 0).all()
    assert ds.splits["train"].images[:, SIZE // 2, SIZE // 2].max() > 0
    assert ds.fingerprint == fingerprint(out)
    assert meta["hazard_types"] == ["box"]
    np.save(out / "train" / "hazard.npy", np.full(len(ds.splits["train"]), -1, np.int8))
    assert fingerprint(out) == ds.fingerprint  # hazard.npy names what blocks a frame; the runs' fingerprint stays
    seqs = ds.splits["train"].sequences(4)
    assert len(seqs) and all(len(set(ds.splits["train"].walk[s].tolist())) == 1 for s in seqs)


def test_too_many_kinds_of_hazard_are_refused_in_one_line(walks, tmp_path, monkeypatch):
    import walkaid.data.build as build

    monkeypatch.setattr(build, "MAX_HAZARD_TYPES", 0)  # the walks name one kind ("box")
    with pytest.raises(UserError, match="name 1 kinds of hazard .* at most 0"):
        build_dataset(walks, tmp_path / "ds", _options())
    assert not (tmp_path / "ds").exists()


def test_fingerprint_is_deterministic_and_tracks_content(walks, tmp_path):
    a = build_dataset(walks, tmp_path / "a", _options())
    b = build_dataset(walks, tmp_path / "b", _options())
    c = build_dataset(walks, tmp_path / "c", _options(seed=5))
    assert a["fingerprint"] == b["fingerprint"]
    assert c["fingerprint"] != a["fingerprint"]
    images = np.load(tmp_path / "a" / "train" / "images.npy", mmap_mode="r+")
    images[0, 5, 5, 0] ^= 1
    images.flush()
    assert fingerprint(tmp_path / "a") != a["fingerprint"]


def test_hand_shortfall_is_reported(walks, tmp_path):
    meta = build_dataset(walks, tmp_path / "ds", _options(hand_per_class=400))
    short = meta["annotation"]["hand_shortfall"]
    for split in ("train", "val", "test"):
        c = meta["splits"][split]
        assert c["hand_positive"] + short[split]["positive"] == 400
        assert c["hand_negative"] + short[split]["negative"] == 400
        assert c["hand_positive"] == c["truth_positive"]


def test_too_few_buildings_is_refused_and_walk_split_is_the_fallback(tmp_path):
    walks = [write_walk(tmp_path / f"w{i}", _speeds(20, i), building="b0" if i < 2 else "b1", seed=i) for i in range(3)]
    with pytest.raises(UserError, match="only 2 building.*--split-by walk"):
        build_dataset(walks, tmp_path / "ds", _options())
    assert not (tmp_path / "ds").exists()
    meta = build_dataset(walks, tmp_path / "ds", _options(split_by="walk"))
    assert sorted(w["split"] for w in meta["walks"]) == ["test", "train", "val"]
    assert load_dataset(tmp_path / "ds").splits["train"].truth.tolist() == [-1] * meta["splits"]["train"]["frames"]


def test_a_walk_without_a_building_is_refused_saying_how_to_split_or_name_it(tmp_path):
    """Found by a helper: the wearer's own recording (no building) in `--walks walks/*` stopped the build."""
    walks = [write_walk(tmp_path / f"w{i}", _speeds(20, i), building=f"b{i}" if i else "", seed=i) for i in range(3)]
    with pytest.raises(UserError, match=r"w0/walk.yaml: no building, and the split is by building .*walkaid run --record.*"
                                        r"building: NAME.*--split-by walk"):
        build_dataset(walks, tmp_path / "ds", _options())
    assert not (tmp_path / "ds").exists()


def test_one_walk_splits_by_time_in_order(tmp_path):
    speeds = [1.0] * 40
    walk = write_walk(tmp_path / "w", speeds, truth=_truth(40, 0), size_px=24)
    with pytest.raises(UserError, match="--split-by time"):
        build_dataset([walk], tmp_path / "refused", _options())
    meta = build_dataset([walk], tmp_path / "ds", _options(split_by="time", val_fraction=0.2, test_fraction=0.25))
    ds = load_dataset(tmp_path / "ds")
    frames = {name: ds.splits[name].frame.tolist() for name in ("train", "val", "test")}
    assert frames["train"] == list(range(0, 22)) and frames["val"] == list(range(22, 30))
    assert frames["test"] == list(range(30, 40))
    assert meta["walks"][0]["frame_ranges"] == {"train": [0, 22], "val": [22, 30], "test": [30, 40]}
    # labels follow their frames across the cut
    assert ds.splits["test"].truth.tolist() == [int(t) for t in _truth(40, 0)[30:]]


def test_no_positives_and_existing_out_are_refused(tmp_path):
    walks = [write_walk(tmp_path / f"w{i}", [0.1] * 12, building=f"b{i}", seed=i) for i in range(3)]
    with pytest.raises(UserError, match="no positives"):
        build_dataset(walks, tmp_path / "ds", _options())
    assert not (tmp_path / "ds").exists()
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["dataset", "build", "--walks", *map(str, walks), "--out", str(out), "--no-progress"]) == 2
    assert (out / "keep.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert main(["dataset", "build", "--walks", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2


@pytest.mark.parametrize("flags, message", [
    (["--window-s", "-1"], "--window-s must be > 0"),
    (["--window-s", "0"], "--window-s must be > 0"),
    (["--min-speed-mps", "6"], "--min-speed-mps must be 0 to 5 m/s"),
    (["--seed", "-1"], "--seed must be 0 or more"),
    (["--size", "4000"], "--size must be 8 to 512 px"),
])
def test_build_refuses_numbers_that_make_no_dataset(tmp_path, capsys, flags, message):
    walks = [write_walk(tmp_path / f"w{i}", _speeds(16, i), building=f"b{i}", seed=i) for i in range(3)]
    assert main(["dataset", "build", "--walks", *map(str, walks), "--out", str(tmp_path / "ds"), "--no-progress", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "ds").exists()


def test_an_import_that_fails_part_way_leaves_nothing_behind(tmp_path, capsys):
    """An unreadable image used to leave a half-written dataset that blocked the retry."""
    src = tmp_path / "jet"
    for e in range(3):
        for i in range(3):
            _jpg(src / f"env{e}" / "free" / f"f{i}.jpg", 180)
            _jpg(src / f"env{e}" / "blocked" / f"b{i}.jpg", 20)
    (src / "env2" / "free" / "f9.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "ds"
    assert main(["dataset", "import-folders", str(src), "--out", str(out), "--size", str(SIZE), "--no-progress"]) == 2
    assert "f9.jpg" in capsys.readouterr().err and not out.exists()
    (src / "env2" / "free" / "f9.jpg").unlink()
    assert main(["dataset", "import-folders", str(src), "--out", str(out), "--size", str(SIZE), "--no-progress"]) == 0
    for size in ("0", "-5"):
        assert main(["dataset", "import-folders", str(src), "--out", str(tmp_path / "x"), "--size", size]) == 2
        assert "--size must be 8 to 512 px" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_stereo_walks_give_six_channels_and_depth(tmp_path):
    walks = [write_walk(tmp_path / f"s{i}", _speeds(16, i), building=f"b{i}", layout="stereo-sbs", seed=i) for i in range(3)]
    meta = build_dataset(walks, tmp_path / "ds", _options())
    ds = load_dataset(tmp_path / "ds")
    assert meta["channels"] == 6 and meta["layout"] == "stereo"
    centre = ds.splits["train"].images[:, SIZE // 2, SIZE // 2]  # (N, 6): left dimmer than right
    assert (centre[:, :3].astype(int) + 60 < centre[:, 3:]).all()
    with pytest.raises(UserError, match="mono"):
        build_dataset(walks, tmp_path / "d2", _options(depth=True))
    mono = [write_walk(tmp_path / f"m{i}", _speeds(16, i), building=f"b{i}", depth=True, seed=i) for i in range(3)]
    build_dataset(mono, tmp_path / "d3", _options(depth=True))
    split = load_dataset(tmp_path / "d3").splits["train"]
    assert split.depth.shape == (len(split), SIZE, SIZE) and split.depth.dtype == np.float16
    np.testing.assert_allclose(split.depth[:, SIZE // 2, SIZE // 2], 1.0 + split.frame, rtol=1e-2)


def test_flip_mono_and_stereo():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, size=(2, 4, 5, 6), dtype=np.uint8)
    flipped = flip_horizontal(images, stereo=True)
    np.testing.assert_array_equal(flipped[..., :3], images[:, :, ::-1, 3:])
    np.testing.assert_array_equal(flipped[..., 3:], images[:, :, ::-1, :3])
    np.testing.assert_array_equal(flip_horizontal(flipped, stereo=True), images)
    mono = images[..., :3]
    np.testing.assert_array_equal(flip_horizontal(mono)[:, :, 0], mono[:, :, -1])
    import torch

    nchw = torch.from_numpy(np.moveaxis(images, -1, 1).copy())
    out = flip_horizontal(nchw, stereo=True, channel_axis=-3)
    np.testing.assert_array_equal(np.moveaxis(out.numpy(), 1, -1), flipped)


def test_pure_helpers():
    split = assign_splits([f"b{i}" for i in range(10)], 0.2, 0.2, seed=3)
    assert sorted(split.values()).count("test") == 2 and list(split.values()).count("val") == 2
    assert assign_splits([f"b{i}" for i in range(10)], 0.2, 0.2, seed=3) == split
    truth = np.array([1, 1, 1, 0, 0, -1, 1], np.int8)
    hand, short = sample_hand_labels(truth, np.full(7, -1, np.int8), 3, np.random.default_rng(0))
    assert (hand == 1).sum() == 3 and (hand == 0).sum() == 2 and short == {1: 0, 0: 1}
    assert (hand[hand >= 0] == truth[hand >= 0]).all()


def _jpg(path, value, size=40):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((size, size, 3), value, np.uint8))


def test_import_gonet_stereo(tmp_path):
    src = tmp_path / "gonet"
    layout = {("hand_labelled_dataset/data_{}_annotation", "positive"): 2, ("hand_labelled_dataset/data_{}_annotation", "negative"): 3,
              ("whole_dataset/data_{}", "positive"): 4, ("whole_dataset/data_{}", "unlabel"): 5}
    for release in ("train", "vali", "test"):
        for (folder, cls), count in layout.items():
            for i in range(count):
                _jpg(src / folder.format(release) / f"{cls}_L" / f"{i}.jpg", 50)
                _jpg(src / folder.format(release) / f"{cls}_R" / f"{i}.jpg", 200)
    meta = import_gonet(src, tmp_path / "ds", size=SIZE, progress=False)
    ds = load_dataset(tmp_path / "ds")
    assert meta["channels"] == 6
    for split in ("train", "val", "test"):
        s = ds.splits[split]
        assert len(s) == 14
        assert s.auto_positive.sum() == 4 and (s.hand_label == 1).sum() == 2 and (s.hand_label == 0).sum() == 3
        assert len(s.unlabelled) == 5
        assert (np.abs(s.images[..., :3].astype(int) - 50) <= 2).all() and (np.abs(s.images[..., 3:].astype(int) - 200) <= 2).all()
    mono = import_gonet(src, tmp_path / "mono", size=SIZE, mono=True, progress=False)
    assert mono["channels"] == 3
    (src / "whole_dataset/data_train/positive_R/3.jpg").unlink()
    with pytest.raises(UserError, match="positive_R: no 3.jpg"):
        import_gonet(src, tmp_path / "broken", size=SIZE, progress=False)


def test_import_folders_splits_by_environment(tmp_path):
    src = tmp_path / "jet"
    for e in range(4):
        for i in range(3 + e):
            _jpg(src / f"env{e}" / "free" / f"f{i}.jpg", 180)
        for i in range(2):
            _jpg(src / f"env{e}" / "blocked" / f"b{i}.jpg", 20)
    assert main(["dataset", "import-folders", str(src), "--out", str(tmp_path / "ds"), "--size", str(SIZE), "--no-progress"]) == 0
    ds = load_dataset(tmp_path / "ds")
    envs = [w["name"] for w in ds.meta["walks"]]
    for split, s in ds.splits.items():
        assert {envs[w] for w in s.walk.tolist()} == set(ds.meta["buildings"][split])
        bright = s.images[:, SIZE // 2, SIZE // 2, 0] > 100
        assert (bright == (s.hand_label == 1)).all()
        assert (s.auto_positive == ((s.hand_label == 1) if split == "train" else False)).all()
    assert sum(len(s) for s in ds.splits.values()) == sum(3 + e + 2 for e in range(4))
    assert main(["dataset", "import-folders", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2


def test_import_folders_names_a_folder_it_leaves_out(tmp_path, caplog):
    """Found by a helper: an environment whose folders were named Free/ and Blocked/ was left out without a word."""
    src = tmp_path / "jet"
    for e in range(4):
        _jpg(src / f"env{e}" / ("Free" if e == 3 else "free") / "f.jpg", 180)
        _jpg(src / f"env{e}" / "blocked" / "b.jpg", 20)
    (src / "env3" / "blocked" / "b.jpg").rename(src / "env3" / "b.jpg")
    (src / ".thumbnails").mkdir()
    assert main(["dataset", "import-folders", str(src), "--out", str(tmp_path / "ds"), "--size", str(SIZE), "--no-progress"]) == 0
    assert [w["name"] for w in load_dataset(tmp_path / "ds").meta["walks"]] == ["env0", "env1", "env2"]
    assert f"{src / 'env3'}: neither free/ nor blocked/ images (named in lower case): not imported" in caplog.text
    assert ".thumbnails" not in caplog.text


def test_import_folders_too_few_environments_names_its_own_remedy(tmp_path, capsys):
    """Two environments: the line speaks of environments, not of --split-by (import-folders has none)."""
    src = tmp_path / "jet"
    for e in range(2):
        _jpg(src / f"env{e}" / "free" / "f.jpg", 180)
    out = tmp_path / "ds"
    assert main(["dataset", "import-folders", str(src), "--out", str(out), "--size", str(SIZE), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "only 2 environment(s) (env0, env1)" in err and "3 or more <env> folders" in err and "--split-by" not in err
    assert main(["dataset", "import-folders", str(src), "--out", str(out), "--val-fraction", "2"]) == 2
    assert "--val-fraction 2.0" in capsys.readouterr().err  # a bad fraction is named first, whatever the folders hold
    assert not out.exists()


def test_load_dataset_validation(walks, tmp_path):
    build_dataset(walks[:4], tmp_path / "ds", _options())
    (tmp_path / "ds" / "val" / "truth.npy").unlink()
    with pytest.raises(UserError, match=r"val/truth\.npy: missing"):
        load_dataset(tmp_path / "ds")
    np.save(tmp_path / "ds" / "val" / "truth.npy", np.zeros(3, np.int8))
    with pytest.raises(UserError, match=r"truth\.npy: 3 rows"):
        load_dataset(tmp_path / "ds")


def test_annotate_command(walks, capsys):
    assert main(["annotate", str(walks[0]), "--horizon", str(HORIZON_M)]) == 0
    out = capsys.readouterr().out
    walk = open_walk(walks[0])
    n_pos = int(speed_rule(walk.telemetry, horizon_m=HORIZON_M).sum())
    assert n_pos > 0
    assert f"{n_pos} positive" in out and (walk.labels["source"] == "auto").sum() == n_pos
    # beside the positives' blocked share: what certifying every frame would give, and how many it certified
    from walkaid.horizon import truth_traversable

    free = truth_traversable(walk.truth, HORIZON_M)
    assert f"against {100 * np.mean(free[free >= 0] == 0):.1f}% if every frame were certified" in out
    certified = speed_rule(walk.telemetry, horizon_m=HORIZON_M)[free == 1].mean()
    assert f"; {100 * certified:.0f}% of the traversable frames certified)" in out
    assert main(["annotate", str(walks[0].parent / "nope")]) == 2


@pytest.mark.parametrize("flags, line", [
    (["--view-fov", "300"], "--view-fov must be 10 to 180 degrees, got 300"),  # was "view must have fov_deg 10-180 ..."
    (["--view-pitch", "-90"], "--view-pitch must be -60 to 80 degrees, got -90"),
])
def test_build_names_the_view_flag_that_is_out_of_range(tmp_path, capsys, flags, line):
    out = tmp_path / "ds"
    assert main(["dataset", "build", "--walks", str(tmp_path / "w"), "--out", str(out), *flags]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"walkaid: error: {line}"] and not out.exists()


def test_info_on_a_file_says_it_is_a_file(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("kept")
    assert main(["dataset", "info", str(tmp_path / "notes.txt")]) == 2  # was "no such dataset folder"
    assert capsys.readouterr().err.strip() == (f"walkaid: error: {tmp_path / 'notes.txt'}: a file, not a dataset folder "
                                               "(`walkaid dataset build` makes one)")


@pytest.mark.parametrize("command", ["import-folders", "import-gonet"])
def test_an_import_source_that_is_a_file_is_named_a_file(tmp_path, capsys, command):
    (tmp_path / "notes.txt").write_text("not a folder")
    assert main(["dataset", command, str(tmp_path / "notes.txt"), "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'notes.txt'}: a file, not a folder (expected" in err[0]


def test_import_folders_takes_the_central_square_of_a_wide_image_as_the_live_loop_does(tmp_path):
    """Found by an audit: a 640x480 frame was stretched to a square (its circle an ellipse), where the live
    loop takes the square of the shorter side about the centre."""
    import cv2

    src = tmp_path / "wide"
    for e in range(3):
        for cls in ("free", "blocked"):
            (src / f"env{e}" / cls).mkdir(parents=True)
            image = np.zeros((48, 64, 3), np.uint8)
            image[:, 8:56] = 200  # the central 48 x 48 square bright, 8 px of black each side
            cv2.imwrite(str(src / f"env{e}" / cls / "0.png"), image)
    assert main(["dataset", "import-folders", str(src), "--out", str(tmp_path / "ds"), "--size", "16", "--no-progress"]) == 0
    images = np.concatenate([s.images for s in load_dataset(tmp_path / "ds").splits.values()])
    assert len(images) == 6 and (images == 200).all()  # stretched, the outer columns were dark


def test_a_walk_cut_short_by_ctrl_c_is_refused_saying_so_and_what_to_do(tmp_path, capsys):
    """Found by a developer walk-through: a walk that `walkaid simulate` wrote until Ctrl-C was refused by build and
    annotate as "the writer did not finish (crashed?)"; nothing had crashed, and nothing said what to do."""
    from walkaid.data.walk import WalkMeta
    from walkaid.data.walk_writer import WalkWriter

    from .helpers import fisheye_frame

    rng = np.random.default_rng(0)
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        with WalkWriter(cut, WalkMeta(fps=3.0, width_px=SIZE, height_px=SIZE, building="b0"), video="png") as writer:
            for i in range(4):
                writer.add(fisheye_frame(SIZE, SIZE, 100, rng), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
            raise KeyboardInterrupt
    for argv in (["dataset", "build", "--walks", str(cut), "--out", str(tmp_path / "ds"), "--no-progress"], ["annotate", str(cut)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "crashed?" not in err, err
        assert f"{cut / 'walk.yaml'}: no frame count: the walk was cut short (stopped or crashed before it was finished)" in err
        assert f"`walkaid replay {cut}` plays the frames it holds; simulate or record it again" in err
    assert not (tmp_path / "ds").exists() and not (cut / "labels.csv").exists()


def test_a_train_split_without_both_hand_classes_is_warned_of_naming_what_train_does(tmp_path, caplog, capsys):
    """Found by a developer walk-through: a build whose train split had no blocked hand label exited 0 with "n/0 hand
    +/-", and `walkaid train` refused the dataset later. It is still built (the GAN stages need no hand labels)."""
    walks = [write_walk(tmp_path / f"w{i}", _speeds(24, i), building="b0", truth=[True] * 24, seed=i) for i in range(3)]
    out = tmp_path / "ds"
    argv = ["dataset", "build", "--walks", *map(str, walks), "--out", str(out), "--split-by", "walk", "--size", str(SIZE),
            "--hand-per-class", "3", "--horizon", str(HORIZON_M), "--no-progress"]
    assert main(argv) == 0
    hand = load_dataset(out).splits["train"].hand_label
    assert (hand == 1).sum() > 0 and (hand == 0).sum() == 0
    warnings = [r for r in caplog.records if r.levelname == "WARNING" and "train split" in r.getMessage()]
    assert len(warnings) == 1, caplog.text
    assert (f"{out}: the train split's hand labels hold {(hand == 1).sum()} traversable and 0 untraversable frames: "
            "`walkaid train all` will refuse this dataset (its classifier needs both classes)") in warnings[0].getMessage()
    assert warnings[0].getMessage().endswith("give the train split walks with frames of both (labels.csv source=hand, or a "
                                             "truth.csv that holds both): more walks, or another --seed")
    caplog.clear()
    mixed = [write_walk(tmp_path / f"m{i}", _speeds(24, i), building="b0", truth=_truth(24, i), seed=i) for i in range(3)]
    assert main([*argv[:3], *map(str, mixed), "--out", str(tmp_path / "ds2"), *argv[8:]]) == 0
    assert "train split's hand labels" not in caplog.text
    # with no labels sampled, the way out is to sample some, not another seed (found by a review)
    none = [*argv[:3], *map(str, mixed), "--out", str(tmp_path / "ds3"), *argv[8:]]
    none[none.index("--hand-per-class") + 1] = "0"
    assert main(none) == 0
    assert "--hand-per-class N samples them from the walks' truth.csv" in caplog.text


def test_mixed_layouts_and_a_walk_listed_twice_are_refused_naming_the_walks(tmp_path, capsys):
    """Found by a developer walk-through: "walks mix layouts ['mono', 'stereo-sbs']" and "a walk is listed twice in
    --walks" named no walk, so which of many to leave out was anyone's guess."""
    mono = [write_walk(tmp_path / f"mono{i}", _speeds(12, i), building=f"b{i}", seed=i) for i in range(2)]
    stereo = write_walk(tmp_path / "stereo", _speeds(12, 2), building="b2", layout="stereo-sbs")
    for walks, line in (
        ([*mono, stereo], f"walks mix layouts ({mono[0]} is mono, {stereo} is stereo-sbs): a dataset is all mono or all stereo-sbs"),
        ([*mono, tmp_path / "x" / ".." / "mono0"], f"--walks: {tmp_path / 'x' / '..' / 'mono0'} is listed twice (as {mono[0]})"),
    ):
        assert main(["dataset", "build", "--walks", *map(str, walks), "--out", str(tmp_path / "ds"), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and line in err, err
        assert not (tmp_path / "ds").exists()
