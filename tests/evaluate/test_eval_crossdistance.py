"""`waveman evaluate cross-distance` on folders built from the committed mHomeGes fixtures."""

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import waveman.train.classifier as classifier
from waveman.evaluate import brightness as br
from waveman.evaluate import crossdistance as cd
from waveman.evaluate.crossdistance import cross_distance
from waveman.io.dataset import open_dataset
from waveman.train.augment import AugmentConfig

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "mhomeges"
PUSH = FIX / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
DOWN = FIX / "longGes_3m" / "810" / "point_810_3m_down.csv.gz"
# The fixture files are cut after three repetitions, so their last segment is a real one: keep it.
FAST = dict(preset="quick", epochs=1, enhancer_iterations=3, progress=False, keep_trailing=True)


def _folder(root: Path, layout):
    for dist, user, gesture, src in layout:
        d = root / f"longGes_{dist}m" / user
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, d / f"point_{user}_{dist}m_{gesture}.csv.gz")
    return root


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    # Two gestures at two distances by two people; the recordings are reused under other names
    # (the mechanics are tested here, not the accuracy).
    return _folder(tmp_path_factory.mktemp("mh"), [
        ("1.2", "806", "push", PUSH), ("1.2", "806", "down", DOWN), ("1.2", "810", "push", PUSH),
        ("1.2", "810", "down", DOWN), ("3", "810", "push", PUSH), ("3", "810", "down", DOWN),
        ("3", "806", "push", PUSH), ("3", "806", "down", DOWN)])


def test_results_schema_groups_and_saved_predictions(folder, tmp_path):
    out = tmp_path / "cd"
    docs = tmp_path / "docs" / "results.md"
    res = cross_distance(folder, folder, out, train_distances=[1.2], test_distances=[3.0], holdout_users=["810"],
                         docs=docs, **FAST)
    disk = json.loads((out / "results.json").read_text())
    assert set(disk["methods"]) == {"baseline", "ours"}
    ds = open_dataset(disk["dataset"]["path"])
    meta = ds.meta
    for name, m in disk["methods"].items():
        assert 0.0 <= m["test_mean"] <= 1.0 and set(m["per_distance"]) == {"3"}
        assert m["seen_participants"]["participants"] == ["U806"]
        assert m["held_out_participants"]["participants"] == ["U810"]
        with np.load(out / "jobs" / f"{name}__s0__fixed" / "predictions.npz") as z:
            idx, ok, tr = z["index"], z["true"] == z["pred"], z["train_idx"]
        d = meta["distance_m"][idx]
        users = meta["participant"]
        assert set(users[tr]) == {"U806"} and set(meta["distance_m"][tr]) == {1.2}
        assert not set(tr) & set(idx)
        assert m["test_mean"] == pytest.approx(ok[d == 3.0].mean())
        held = (d == 3.0) & (users[idx] == "U810")
        assert m["held_out_participants"]["test_mean"] == pytest.approx(ok[held].mean())
        near = (d == 1.2) & (users[idx] == "U806")  # the held-out repetitions at the training distance
        assert m["near_heldout"]["num"] == near.sum() > 0
        assert m["per_participant"]["U810"] == pytest.approx(ok[held].mean())
        assert m["per_participant"]["U806"] == pytest.approx(ok[(d == 3.0) & (users[idx] == "U806")].mean())
        with np.load(out / "jobs" / f"{name}__s0__fixed" / "predictions.npz") as z:
            wrong = held & ~ok
            pairs = [f"{t}>{p}" for t, p in zip(z["true"][wrong], z["pred"][wrong])]
        assert m["confusions"] == {k: pairs.count(k) for k in m["confusions"]}  # counts of the saved answers
        assert sum(m["confusions"].values()) == len(pairs)  # two gestures: at most two kinds of confusion
    # the late fusion of the two views, recomputed here from the two saved files
    with np.load(out / "jobs" / "ours__s0__fixed" / "predictions.npz") as a, \
            np.load(out / "jobs" / "baseline__s0__fixed" / "predictions.npz") as b:
        fused = a["classes"][np.argmax(np.log(np.clip(a["prob"], 1e-6, None)) * a["usable"][:, None]
                                       + np.log(np.clip(b["prob"], 1e-6, None)) * b["usable"][:, None], axis=1)]
        far = meta["distance_m"][a["index"]] == 3.0
        assert disk["fusion"]["ours+baseline"]["test_mean"] == pytest.approx(np.mean(fused[far] == a["true"][far]))
    md = (out / "report.md").read_text()
    assert "never trained on (U810)" in md and "3 m" in md and "Per participant" in md
    assert "ours+baseline (late fusion)" in md
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_keep-trailing -->" in docs.read_text()
    # a rerun reads the saved jobs back
    stamp = (out / "jobs" / "ours__s0__fixed" / "result.json").stat().st_mtime_ns
    cross_distance(folder, folder, out, train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], **FAST)
    assert (out / "jobs" / "ours__s0__fixed" / "result.json").stat().st_mtime_ns == stamp


def test_leave_one_distance_out(folder, tmp_path):
    res = cross_distance(folder, folder, tmp_path / "lodo", test_distances=[1.2, 3.0], leave_one_distance_out=True,
                         methods=["baseline"], **FAST)
    m = res["methods"]["baseline"]
    assert set(m["per_distance"]) == {"1.2", "3"}
    assert m["test_mean"] == pytest.approx(np.mean(list(m["per_distance"].values())))
    for d, other in (("1.2", 3.0), ("3", 1.2)):
        with np.load(tmp_path / "lodo" / "jobs" / f"baseline__s0__lodo-{d}" / "predictions.npz") as z:
            meta = open_dataset(res["dataset"]["path"]).meta
            assert set(meta["distance_m"][z["train_idx"]]) == {other}



def test_leave_one_distance_out_co_trains_each_fold_with_the_teacher_of_that_fold(folder, tmp_path, monkeypatch):
    teachers = []
    real_fit = classifier.fit

    def spy(*a, **kw):
        if kw.get("teacher") is not None:
            teachers.append((kw["test_idx"], kw["teacher"]))
        return real_fit(*a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    cross_distance(folder, folder, tmp_path / "lodo", test_distances=[1.2, 3.0], leave_one_distance_out=True,
                   methods=["baseline", "ours"], adapt="co-pooled", **FAST)
    assert len(teachers) == 2
    for d, (te, teacher) in zip(("1.2", "3"), teachers):
        with np.load(tmp_path / "lodo" / "jobs" / f"baseline__s0__lodo-{d}" / "predictions.npz") as z:
            np.testing.assert_array_equal(z["index"], te)
            np.testing.assert_array_equal(z["prob"], teacher)


def test_bad_input_is_named_before_training(folder, tmp_path):
    other = _folder(tmp_path / "other", [("3", "820", "clap", DOWN)])
    with pytest.raises(ValueError, match=r"clap"):
        cross_distance(folder, other, tmp_path / "o", train_distances=[1.2], test_distances=[3.0], **FAST)
    with pytest.raises(ValueError, match="not a folder"):
        cross_distance(tmp_path / "nope", folder, tmp_path / "o", **FAST)
    with pytest.raises(ValueError, match="holdout"):
        cross_distance(folder, folder, tmp_path / "o", train_distances=[1.2], test_distances=[3.0],
                       holdout_users=["999"], **FAST)
    with pytest.raises(ValueError, match="training distances"):
        cross_distance(folder, folder, tmp_path / "o", train_distances=[2.0], test_distances=[3.0], **FAST)
    with pytest.raises(ValueError, match="same folder"):
        cross_distance(folder, other, tmp_path / "o", test_distances=[3.0], leave_one_distance_out=True, **FAST)
    assert not (tmp_path / "o" / "jobs").exists()


def test_dataset_drops_the_last_segment_of_every_file_unless_kept(small_folder, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dropped = open_dataset(cd.build_dataset(small_folder, small_folder, [1.2], [3.0], tmp_path, progress=False))
        kept = open_dataset(cd.build_dataset(small_folder, small_folder, [1.2], [3.0], tmp_path, progress=False,
                                             keep_trailing=True))
    assert dropped.path != kept.path  # one file each: a kept-trailing dataset is never reused for a dropped one
    files = {(str(u), str(g), float(d)) for u, g, d in zip(kept.meta["participant"], kept.meta["gesture"], kept.meta["distance_m"])}
    assert len(files) == 6 and len(kept) - len(dropped) == len(files)
    rep = np.asarray(kept.meta["repetition"])
    assert sorted(rep) == sorted(list(np.asarray(dropped.meta["repetition"])) + [int(rep.max())] * len(files))


@pytest.fixture(scope="module")
def small_folder(tmp_path_factory):
    return _folder(tmp_path_factory.mktemp("mh_small"), [
        ("1.2", "806", "push", PUSH), ("1.2", "806", "down", DOWN), ("3", "806", "push", PUSH),
        ("3", "806", "down", DOWN), ("3", "810", "push", PUSH), ("3", "810", "down", DOWN)])


# -- training options (augmentation of the aligned pipeline) --------------------------------------

def test_train_options_per_method_and_mode():
    assert cd.train_options("ours") == {}  # the default is plain training
    ours = cd.train_options("ours", "augmented")
    assert ours == cd.MHOMEGES_TRAIN["ours"] and ours is not cd.MHOMEGES_TRAIN["ours"]
    assert AugmentConfig.from_dict(ours["augment"]).active  # valid options, and they do something
    assert cd.train_options("baseline", "augmented") == {}  # raw room-scale windows: not augmented
    assert cd.train_options("ours", "plain") == {}
    with pytest.raises(ValueError, match="training"):
        cd.train_options("ours", "fancy")


def test_train_config_keeps_the_preset_and_explicit_epochs():
    opts = cd.train_options("ours", "augmented")
    q = cd.train_config("ours", "quick", None, 3, opts)
    assert q.epochs == classifier.PRESETS["quick"]["train"]["epochs"] and q.seed == 3
    assert q.augment == opts["augment"] and q.method == "ours" and q.attention == "dbca" and q.enhance
    assert cd.train_config("ours", "full", None, 0, opts).epochs == 70
    assert cd.train_config("ours", "quick", 5, 0, opts).epochs == 5
    plain = cd.train_config("ours", "full", None, 1, {})
    assert plain == classifier.TrainConfig.for_method("ours", epochs=70, seed=1)


def _record_fit(monkeypatch) -> dict:
    """method -> the TrainConfig of its last ``classifier.fit`` call (the real fit still runs)."""
    seen = {}
    real_fit = classifier.fit

    def spy(*a, **kw):
        seen[kw["method"]] = kw.get("train_config")
        return real_fit(*a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    return seen


def test_augmented_training_is_recorded_and_plain_is_the_default(small_folder, tmp_path, monkeypatch):
    folder = small_folder
    seen = _record_fit(monkeypatch)
    out = tmp_path / "cd"
    with pytest.raises(ValueError, match="training"):
        cd.cross_distance(folder, folder, out, train_distances=[1.2], test_distances=[3.0], training="x", **FAST)
    res = cd.cross_distance(folder, folder, out, train_distances=[1.2], test_distances=[3.0], holdout_users=["810"],
                            training="augmented", **FAST)
    assert seen["baseline"] is None  # the plain call, as before
    cfg = seen["ours"]
    assert cfg.augment == cd.MHOMEGES_TRAIN["ours"]["augment"] and cfg.epochs == 1 and cfg.seed == 0
    assert res["train_options"] == {"baseline": {}, "ours": cd.MHOMEGES_TRAIN["ours"]}
    ours_job = json.loads((out / "jobs" / "ours__s0__fixed" / "result.json").read_text())
    base_job = json.loads((out / "jobs" / "baseline__s0__fixed" / "result.json").read_text())
    assert ours_job["settings"]["train"] == cd.MHOMEGES_TRAIN["ours"]
    assert "train" not in base_job["settings"]  # plain jobs keep the settings they were saved with
    report = (out / "report.md").read_text()
    assert "Training options" in report and '"augment"' in report
    # plain training (the default) redoes the augmented job only (its saved settings no longer match)
    seen.clear()
    cd.cross_distance(folder, folder, out, train_distances=[1.2], test_distances=[3.0], holdout_users=["810"],
                      **FAST)
    assert set(seen) == {"ours"} and seen["ours"] is None
    assert "train" not in json.loads((out / "jobs" / "ours__s0__fixed" / "result.json").read_text())["settings"]
    assert "Training options" not in (out / "report.md").read_text()


def test_a_dropout_range_reaches_the_augmented_methods_only_and_names_the_section(small_folder, tmp_path, monkeypatch):
    seen = _record_fit(monkeypatch)
    from waveman.configio import ConfigError
    _rejected_before_any_work(small_folder, tmp_path, seen, "augment|keep", (
        ({"augment_keep": [0.1, 1.0]}, ValueError),  # plain training has no dropout
        ({"training": "augmented", "augment_keep": [0.1]}, ValueError),
        ({"training": "augmented", "augment_keep": [0.5, 0.2]}, ConfigError)))
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, train_distances=[1.2], test_distances=[3.0],
                            holdout_users=["810"], training="augmented", augment_keep=[0.1, 1.0], docs=docs, **FAST)
    assert seen["baseline"] is None  # the raw pipeline still trains plainly
    want = {**cd.MHOMEGES_TRAIN["ours"]["augment"], "keep": [0.1, 1.0]}
    assert seen["ours"].augment == want and cd.MHOMEGES_TRAIN["ours"]["augment"]["keep"] == [0.4, 1.0]
    assert json.loads((out / "jobs" / "ours__s0__fixed" / "result.json").read_text())["settings"]["train"] \
        == {"augment": want}
    assert res["augment_keep"] == [0.1, 1.0]
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_augmented_keep-trailing_dropout-0.1-1 -->" \
        in docs.read_text()


def test_farther_and_turned_views_reach_the_augmented_methods_only_and_name_the_section(small_folder, tmp_path,
                                                                                       monkeypatch):
    seen = _record_fit(monkeypatch)
    from waveman.configio import ConfigError
    _rejected_before_any_work(small_folder, tmp_path, seen, "_views", (
        ({"far_views": [6.0]}, ValueError),  # plain training shows the instances as recorded
        ({"training": "augmented", "far_views": [-6.0]}, ConfigError),
        ({"yaw_views": [20.0]}, ValueError), ({"training": "augmented", "yaw_views": [120.0]}, ConfigError)))
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, train_distances=[1.2], test_distances=[3.0],
                            holdout_users=["810"], training="augmented", far_views=[6.0, 3.0], yaw_views=[20.0],
                            docs=docs, **FAST)
    assert seen["baseline"] is None
    assert seen["ours"].far_views_db == (3.0, 6.0) and seen["ours"].yaw_views_deg == (-20.0, 20.0)
    assert res["far_views_db"] == [3.0, 6.0] and res["yaw_views_deg"] == [20.0]
    job = json.loads((out / "jobs" / "ours__s0__fixed" / "result.json").read_text())
    assert job["settings"]["train"]["far_views_db"] == [3.0, 6.0]
    assert job["settings"]["train"]["yaw_views_deg"] == [-20.0, 20.0]
    # the parent featurised each view once, for the jobs: the recorded features of both methods and four
    # views of the aligned one (the raw baseline uses the recorded ones only)
    assert len(list((out / "features").glob("*.npz"))) == 6
    report = (out / "report.md").read_text()
    assert "Farther views" in report and "Turned views" in report
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_augmented_keep-trailing_far-3-6db_yaw-20deg -->" \
        in docs.read_text()


def test_a_brightness_split_rescores_the_saved_answers_without_training(small_folder, tmp_path, monkeypatch):
    seen = _record_fit(monkeypatch)
    _rejected_before_any_work(small_folder, tmp_path, seen, "brightness split", (
        ({"brightness_split": ["push"]}, ValueError), ({"brightness_split": ["push", "push"]}, ValueError),
        ({"brightness_split": ["push", "clap"]}, ValueError)))  # clap is not trained
    run = dict(train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], **FAST)
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    plain = cd.cross_distance(small_folder, small_folder, out, **run)
    seen.clear()
    import waveman.train.adapt as adapt
    monkeypatch.setattr(adapt, "SPLIT_MIN_ROWS", 2)  # the fixture's sessions hold 3 instances of each gesture
    res = cd.cross_distance(small_folder, small_folder, out, brightness_split=["down", "push"], docs=docs, **run)
    assert not seen  # the saved jobs are rescored, none is retrained
    ds = open_dataset(res["dataset"]["path"])
    bright = br.brightness(ds)
    assert np.isfinite(bright).all() and len(list((out / "features").glob("brightness-*.npy"))) == 1
    np.testing.assert_allclose(bright[0], np.mean(np.concatenate([f.snr for f in ds[0].frames])), rtol=1e-6)
    order = res["brightness_split"]
    # the fixture trains on 2 instances of each gesture, too few to compare (brightness_order's min_each=3)
    assert order == {"pair": ["down", "push"], "training_sessions": 0, "brighter_in": 0, "d_min": None,
                     "d_median": None} and plain["brightness_split"] is None
    sess = cd.sessions(ds.meta)
    moved = 0
    for name in ("baseline", "ours"):
        a = cd.answers(out / "jobs" / f"{name}__s0__fixed")
        split = br.split_answers(a, bright, sess, ["down", "push"])
        moved += int(np.abs(split["prob"] - a["prob"]).max() > 1e-3)
        np.testing.assert_allclose(split["prob"].sum(1)[a["usable"]], 1.0, atol=1e-5)
        want = cd.score(ds.meta, split, a["train_idx"], [1.2], [3.0])
        assert res["methods"][name]["test_mean"] == pytest.approx(want["test_mean"])
    assert moved  # the split did re-weight answers
    fused = cd.fuse([out / "jobs" / "ours__s0__fixed", out / "jobs" / "baseline__s0__fixed"])
    want = cd.score(ds.meta, br.split_answers(fused, bright, sess, ["down", "push"]), a["train_idx"], [1.2], [3.0])
    assert res["fusion"]["ours+baseline"]["test_mean"] == pytest.approx(want["test_mean"])
    assert "Brightness split" in (out / "report.md").read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_keep-trailing_split-down-push -->" in docs.read_text()


def test_brightness_order_compares_the_pair_within_each_training_session():
    g = np.array(["lift"] * 4 + ["up"] * 4 + ["lift"] * 4 + ["up"] * 4 + ["lift"] * 2 + ["up"] * 2, dtype=object)
    meta = {"gesture": g, "participant": np.array(["U1"] * 8 + ["U2"] * 8 + ["U3"] * 4, dtype=object),
            "distance_m": np.full(len(g), 1.2)}
    b = np.array([11, 12, 11, 12, 1, 2, 1, 2] + [20, 21, 20, 21, 25, 26, 25, 26] + [0, 0, 9, 9], float)
    b[8:16] += 100  # another level in the second session: only the difference within a session counts
    o = br.brightness_order(g, cd.sessions(meta), b, np.arange(len(g)), ["lift", "up"])
    assert o["training_sessions"] == 2 and o["brighter_in"] == 1  # U3 has too few of each
    assert o["d_min"] == pytest.approx(-10.0) and o["d_median"] == pytest.approx(5.0)  # +10 / 0.5, -5 / 0.5


# -- session adaptation ---------------------------------------------------------------------------

def test_sessions_are_participant_and_distance():
    meta = {"participant": np.array(["U806", "U806", "U810"], dtype=object), "distance_m": np.array([1.2, 3.0, 3.0])}
    assert list(cd.sessions(meta)) == ["U806@1.2m", "U806@3m", "U810@3m"]
    assert cd.train_options("baseline", adapt="session") == {"adapt": "session"}
    assert cd.train_options("ours", "augmented", "session") == {**cd.MHOMEGES_TRAIN["ours"], "adapt": "session"}
    assert cd.train_options("ours", adapt="self") == {"adapt": "self"}
    assert cd.train_options("ours", adapt="self-pooled") == {"adapt": "self-pooled"}
    with pytest.raises(ValueError, match="adapt"):
        cd.train_options("ours", adapt="per-user")


def test_session_adaptation_is_recorded_and_reaches_fit(small_folder, tmp_path, monkeypatch):
    seen = {}
    real_fit = classifier.fit

    def spy(*a, **kw):
        seen[kw["method"]] = (kw.get("train_config"), kw.get("sessions"))
        return real_fit(*a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, train_distances=[1.2], test_distances=[3.0],
                            holdout_users=["810"], adapt="session", docs=docs, **FAST)
    for method in ("baseline", "ours"):
        cfg, sess = seen[method]
        assert cfg.adapt == "session" and cfg.epochs == 1
        assert set(sess) == {"U806@1.2m", "U806@3m", "U810@3m"}
        assert json.loads((out / "jobs" / f"{method}__s0__fixed" / "result.json").read_text())["settings"]["train"] \
            == {"adapt": "session"}
    assert res["adapt"] == "session"
    assert "Session adaptation" in (out / "report.md").read_text()
    # beside the plain run's section
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_session_keep-trailing -->" in docs.read_text()


def _rejected_before_any_work(folder, tmp_path, seen, match, cases):
    """Each (options, error) of ``cases`` fails with ``error`` before any reading or training."""
    for bad, err in cases:
        with pytest.raises(err, match=match):
            cd.cross_distance(folder, folder, tmp_path / "bad", train_distances=[1.2], test_distances=[3.0],
                              **bad, **FAST)
    assert not seen and not (tmp_path / "bad").exists()


def test_unlabelled_distances_join_the_pooled_adaptation_and_no_score(small_folder, tmp_path, monkeypatch):
    # two full sessions at 2.1 m: a session of one instance per gesture keeps no pseudo-label
    folder = _folder(tmp_path / "mh", [("2.1", u, g, src) for u in ("806", "810") for g, src in
                                       (("push", PUSH), ("down", DOWN))])
    for p in small_folder.rglob("*.csv.gz"):  # the small folder's 1.2 m and 3 m files beside them
        dst = folder / p.relative_to(small_folder)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(p, dst)
    seen = _record_fit(monkeypatch)
    _rejected_before_any_work(folder, tmp_path, seen, "unlabelled", (
        ({"unlabelled_distances": [2.1]}, ValueError),  # nothing pools the test rows
        ({"adapt": "session", "unlabelled_distances": [2.1]}, ValueError),
        ({"adapt": "self-pooled", "unlabelled_distances": [3.0]}, ValueError),  # a test distance
        ({"adapt": "self-pooled", "unlabelled_distances": [2.4]}, ValueError)))  # not recorded
    run = dict(train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], adapt="self-pooled", **FAST)
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(folder, folder, out, unlabelled_distances=[2.1], docs=docs, **run)
    plain = cd.cross_distance(folder, folder, tmp_path / "plain", **run)
    meta = open_dataset(res["dataset"]["path"]).meta
    d = np.asarray(meta["distance_m"], float)
    for method in ("baseline", "ours"):
        with np.load(out / "jobs" / f"{method}__s0__fixed" / "predictions.npz") as z:
            idx, ok, tr = z["index"], z["true"] == z["pred"], z["train_idx"]
            prob = dict(zip(idx, z["prob"]))
        assert set(d[tr]) == {1.2} and np.isclose(d[idx], 2.1).sum() == np.isclose(d, 2.1).sum() > 0
        m = res["methods"][method]
        far = np.isclose(d[idx], 3.0)
        assert m["test_mean"] == pytest.approx(ok[far].mean()) and m["num"] == far.sum()
        assert m["unlabelled"]["num"] == np.isclose(d[idx], 2.1).sum() and set(m["unlabelled"]["per_distance"]) == {"2.1"}
        assert m["unlabelled"]["test_mean"] == pytest.approx(ok[~far & np.isclose(d[idx], 2.1)].mean())
        assert "unlabelled" not in plain["methods"][method]
        # the pool is what the fine-tuned copy learns from: the far answers differ from those of the run without it
        pmeta = open_dataset(plain["dataset"]["path"]).meta
        with np.load(tmp_path / "plain" / "jobs" / f"{method}__s0__fixed" / "predictions.npz") as z:
            key = lambda m, i: (m["participant"][i], m["gesture"][i], m["repetition"][i])
            before = {key(pmeta, i): p for i, p in zip(z["index"], z["prob"])}
        pairs = [(prob[i], before[key(meta, i)]) for i in idx[far]]
        assert len(pairs) == far.sum() and not all(np.allclose(a, b) for a, b in pairs)
        assert json.loads((out / "jobs" / f"{method}__s0__fixed" / "result.json").read_text())["settings"][
            "unlabelled_distances"] == [2.1]
    assert res["unlabelled_distances"] == [2.1]
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_self-pooled_keep-trailing_unlabelled2.1m -->" \
        in docs.read_text()


def test_self_training_options_reach_every_method_and_name_the_section(small_folder, tmp_path, monkeypatch):
    seen = _record_fit(monkeypatch)
    st = {"self_train_keep": 0.8, "self_train_epochs": 2}
    assert cd.train_options("ours", adapt="self-pooled", self_train=st) == {"adapt": "self-pooled", **st}
    from waveman.configio import ConfigError
    _rejected_before_any_work(small_folder, tmp_path, seen, "self.train", (
        ({"adapt": "session", "self_train": st}, ValueError),   # nothing self-trains
        ({"adapt": "self-pooled", "self_train": {"self_train_keep": 2.0}}, ConfigError),
        ({"adapt": "self-pooled", "self_train": {"rounds": 3}}, ValueError)))
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, train_distances=[1.2], test_distances=[3.0],
                            holdout_users=["810"], adapt="self-pooled", docs=docs,
                            self_train={**st, "self_train_epochs": None, "self_train_keep": 0.8}, **FAST)
    for method in ("baseline", "ours"):  # None: the default
        assert (seen[method].self_train_keep, seen[method].self_train_epochs) == (0.8, 3)
    assert res["self_train"] == {"self_train_keep": 0.8}
    assert "most confident 80%" in (out / "report.md").read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_self-pooled_keep-trailing_self-train-k0.8-e3 -->" \
        in docs.read_text()
    assert cd.docs_section(["ours"], [], False, "co-pooled", self_train={"self_train_keep": 0.5}) \
        == "cross_distance_co-pooled"  # the defaults name no suffix


def test_propagation_reaches_every_method_and_names_the_section(small_folder, tmp_path, monkeypatch):
    seen = _record_fit(monkeypatch)
    assert cd.train_options("ours", adapt="co-pooled", propagate=5)["propagate_k"] == 5
    assert cd.train_options("baseline", adapt="co-pooled", propagate=5)["propagate_k"] == 5  # the teacher too
    from waveman.configio import ConfigError
    _rejected_before_any_work(small_folder, tmp_path, seen, "propagate", (
        ({"adapt": "none", "propagate": 3}, ValueError), ({"adapt": "session", "propagate": -2}, ConfigError)))
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, train_distances=[1.2], test_distances=[3.0],
                            holdout_users=["810"], adapt="session", propagate=3, docs=docs, **FAST)
    for method in ("baseline", "ours"):
        assert seen[method].propagate_k == 3
        assert json.loads((out / "jobs" / f"{method}__s0__fixed" / "result.json").read_text())["settings"]["train"] \
            == {"adapt": "session", "propagate_k": 3}
    assert res["propagate"] == 3
    assert "3 nearest rows" in (out / "report.md").read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_session_keep-trailing_propagate-k3 -->" \
        in docs.read_text()


# -- Table III ablation rows on real recordings ---------------------------------------------------

def test_ablation_variants_train_with_their_switches_and_their_base_spec(small_folder, tmp_path, monkeypatch):
    trained = {}
    real_fit = classifier.fit

    def spy(*a, **kw):
        res = real_fit(*a, **kw)
        trained.setdefault(kw["method"], []).append((res.config, res.spec))
        return res

    monkeypatch.setattr(classifier, "fit", spy)
    with pytest.raises(ValueError, match="alignment\\+enhancement"):  # the error lists the variants
        cd.cross_distance(small_folder, small_folder, tmp_path / "x", train_distances=[1.2], test_distances=[3.0],
                          methods=["enhancement"], **FAST)
    assert not trained  # rejected before any training
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    for adapt in ("none", "session"):  # the plain fit call and the train_config path
        res = cd.cross_distance(small_folder, small_folder, out / adapt, train_distances=[1.2], test_distances=[3.0],
                                holdout_users=["810"], methods=["alignment", "attention"], adapt=adapt, docs=docs,
                                **FAST)
        assert res["methods"]["alignment"]["variant"] == {"method": "ours", "attention": "none", "enhance": False}
        assert res["methods"]["attention"]["variant"] == {"method": "baseline", "attention": "dbca"}
        job = json.loads((out / adapt / "jobs" / "alignment__s0__fixed" / "result.json").read_text())
        assert job["settings"]["variant"] == {"attention": "none", "enhance": False}
    (a_plain, a_spec), (a_sess, _) = trained["ours"]
    (b_plain, b_spec), (b_sess, _) = trained["baseline"]
    for cfg in (a_plain, a_sess):
        assert cfg.attention == "none" and not cfg.enhance and cfg.align_method == "paper"
    for cfg in (b_plain, b_sess):
        assert cfg.attention == "dbca" and not cfg.enhance and cfg.align_method == "none"
    assert a_sess.adapt == "session" and a_plain.adapt == "none"
    assert a_spec.key() == cd.mhomeges_spec("ours").key() and b_spec.key() == cd.mhomeges_spec("baseline").key()
    text = docs.read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_ablation_keep-trailing -->" in text
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_session_ablation_keep-trailing -->" in text
    assert cd.docs_section(["baseline", "ours"], ["U816", "813"], False, "session") == "cross_distance_holdout_session"
    assert cd.docs_section(["baseline", "ours"], ["810", "U806"], False, "session") \
        == "cross_distance_holdout-806-810_session"  # other held-out participants are named
    assert cd.docs_section(["ours", "alignment"], [], False, "self-pooled", "augmented") \
        == "cross_distance_self-pooled_augmented_ablation"
    # other distances than the issue's near/far sets get their own section; the order does not matter
    assert cd.docs_section(["baseline"], ["813", "816"], False, "co-pooled", "augmented", [2.4, 1.2, 1.8]) \
        == "cross_distance_holdout_train1.2-2.4m_co-pooled_augmented"
    assert cd.docs_section(["baseline"], [], False, "none", "plain", [1.65, 1.5, 1.35, 1.2], [3.0]) == "cross_distance_test3m"
    assert cd.docs_section(["baseline"], [], True, "none", "plain", [1.2, 1.5], [3.0]) == "cross_distance_lodo"
    assert cd.docs_section(["baseline", "alignment"], ["813"], False, "session", "plain", keep_trailing=True) \
        == "cross_distance_holdout-813_session_ablation_keep-trailing"


def _saved(path: Path, index, prob, usable, pred):
    path.mkdir(parents=True)
    classes = np.array(["down", "push"])
    np.savez(path / "predictions.npz", index=np.asarray(index), true=np.array(["push"] * len(index)),
             pred=np.asarray(pred), prob=np.asarray(prob, np.float32), usable=np.asarray(usable), classes=classes)


def test_fuse_multiplies_probabilities_and_leaves_unusable_rows_to_the_other_model(tmp_path):
    # row 0: a is sure of "down", b mildly of "push" -> down; row 1: a leans to push, b is sure of down -> down;
    # row 2: unusable for a (zeros) -> b decides; row 3: unusable for both -> a's saved answer
    _saved(tmp_path / "a", [5, 6, 7, 8], [[0.95, 0.05], [0.45, 0.55], [0, 0], [0, 0]], [True, True, False, False],
           ["down", "push", "", "?"])
    _saved(tmp_path / "b", [5, 6, 7, 8], [[0.4, 0.6], [0.9, 0.1], [0.2, 0.8], [0, 0]], [True, True, True, False],
           ["push", "down", "push", "x"])
    f = cd.fuse([tmp_path / "a", tmp_path / "b"])
    assert list(f["index"]) == [5, 6, 7, 8]
    assert list(f["pred"]) == ["down", "down", "push", "?"]  # row 1: 0.45*0.9 > 0.55*0.1
    _saved(tmp_path / "c", [5, 6, 7, 9], [[1, 0]] * 4, [True] * 4, ["down"] * 4)
    with pytest.raises(ValueError, match="same rows"):
        cd.fuse([tmp_path / "a", tmp_path / "c"])
    assert cd.fusion_pairs(["baseline", "ours", "alignment", "attention"]) == [
        ("ours", "baseline"), ("alignment", "baseline")]
    assert cd.fusion_pairs(["ours", "attention"]) == []


def test_an_ensemble_answers_with_the_mean_of_its_members_probabilities(tmp_path):
    # row 0: the members disagree, the mean picks push (0.55); row 1: unusable -> the first member's answer
    _saved(tmp_path / "m0", [5, 6], [[0.8, 0.2], [0, 0]], [True, False], ["down", "none"])
    _saved(tmp_path / "m1", [5, 6], [[0.1, 0.9], [0, 0]], [True, False], ["push", "none"])
    e = cd.answers([tmp_path / "m0", tmp_path / "m1"])
    assert list(e["pred"]) == ["push", "none"]
    np.testing.assert_allclose(e["prob"][0], [0.45, 0.55])
    assert list(cd.answers(tmp_path / "m0")["pred"]) == ["down", "none"]  # one folder: that model
    # an ensemble fuses like one model: 0.45 * 0.9 (down) against 0.55 * 0.1 (push)
    _saved(tmp_path / "b", [5, 6], [[0.9, 0.1], [0.5, 0.5]], [True, True], ["down", "down"])
    assert list(cd.fuse([[tmp_path / "m0", tmp_path / "m1"], tmp_path / "b"])["pred"]) == ["down", "down"]
    _saved(tmp_path / "m2", [5, 7], [[1, 0]] * 2, [True] * 2, ["down"] * 2)
    with pytest.raises(ValueError, match="same rows"):
        cd.answers([tmp_path / "m0", tmp_path / "m2"])


def test_ensemble_members_train_with_their_own_seeds_and_teachers(small_folder, tmp_path, monkeypatch):
    seen = []
    real_fit = classifier.fit

    def spy(*a, **kw):
        seen.append((kw["method"], kw["train_config"].seed))
        return real_fit(*a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    run = dict(train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], adapt="co-pooled",
               methods=["ours", "baseline"], **FAST)
    with pytest.raises(ValueError, match="members"):
        cd.cross_distance(small_folder, small_folder, tmp_path / "x", members=0, **run)
    assert not seen
    out, docs = tmp_path / "cd", tmp_path / "results.md"
    res = cd.cross_distance(small_folder, small_folder, out, members=2, docs=docs, **run)
    assert sorted(seen) == [("baseline", 0), ("baseline", 1000), ("ours", 0), ("ours", 1000)]
    job = json.loads((out / "jobs" / "ours__s0-m1__fixed" / "result.json").read_text())
    assert job["settings"]["teacher"] == "baseline__s0-m1"
    for method in ("ours", "baseline"):  # the method's score is that of the mean of its members' probabilities
        probs = []
        for name in (f"{method}__s0__fixed", f"{method}__s0-m1__fixed"):
            with np.load(out / "jobs" / name / "predictions.npz") as z:
                probs.append(z["prob"])
                index, true, usable, classes, train_idx = (
                    z[k] for k in ("index", "true", "usable", "classes", "train_idx"))
        pred = np.where(usable, classes[np.mean(probs, 0).argmax(1)], "none")
        meta = open_dataset(res["dataset"]["path"]).meta
        want = cd.score(meta, {"index": index, "true": true, "pred": pred}, train_idx, [1.2], [3.0])
        assert res["methods"][method]["test_mean"] == pytest.approx(want["test_mean"])
    assert res["members"] == 2
    assert "mean of the probabilities of 2 models" in (out / "report.md").read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_co-pooled_keep-trailing_members-2 -->" \
        in docs.read_text()
    seen.clear()
    one = cd.cross_distance(small_folder, small_folder, out, **run)  # member 0 is the seed's single model
    assert not seen and one["members"] == 1


def test_co_training_takes_the_baselines_saved_answers_as_the_teacher(small_folder, tmp_path, monkeypatch):
    seen = {}
    real_fit = classifier.fit

    def spy(*a, **kw):
        seen[kw["method"]] = (kw["train_config"].adapt, kw.get("teacher"))
        return real_fit(*a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    run = dict(train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], adapt="co-pooled", **FAST)
    with pytest.raises(ValueError, match="co-pooled.*baseline"):
        cd.cross_distance(small_folder, small_folder, tmp_path / "x", methods=["ours"], **run)
    assert not seen
    out = tmp_path / "cd"
    res = cd.cross_distance(small_folder, small_folder, out, methods=["ours", "baseline"], **run)
    assert seen["baseline"] == ("self-pooled", None)  # the teacher self-trains on its own answers
    adapt, teacher = seen["ours"]
    with np.load(out / "jobs" / "baseline__s0__fixed" / "predictions.npz") as z:
        np.testing.assert_array_equal(teacher, z["prob"])
    job = json.loads((out / "jobs" / "ours__s0__fixed" / "result.json").read_text())
    assert adapt == "co-pooled" and job["settings"]["train"] == {"adapt": "co-pooled"}
    assert job["settings"]["teacher"] == "baseline__s0"
    assert res["train_options"] == {"ours": {"adapt": "co-pooled"}, "baseline": {"adapt": "self-pooled"}}
    assert "Co-training" in (out / "report.md").read_text()


def test_a_process_pool_gives_the_same_answers_and_trains_the_teachers_first(small_folder, tmp_path):
    run = dict(train_distances=[1.2], test_distances=[3.0], holdout_users=["810"], adapt="co-pooled",
               methods=["baseline", "ours"], seeds=[0, 1], **FAST)
    with pytest.raises(ValueError, match="workers"):
        cd.cross_distance(small_folder, small_folder, tmp_path / "bad", workers=0, **run)
    from waveman.cli import main
    assert main(["evaluate", "cross-distance", "--train-data", str(small_folder), "--test-data", str(small_folder),
                 "--workers", "0", "--out", str(tmp_path / "bad")]) == 2  # not "one per core"
    assert not (tmp_path / "bad").exists()
    one = cd.cross_distance(small_folder, small_folder, tmp_path / "one", workers=1, **run)
    two = cd.cross_distance(small_folder, small_folder, tmp_path / "two", workers=2, **run)
    for name in ("baseline__s0__fixed", "baseline__s1__fixed", "ours__s0__fixed", "ours__s1__fixed"):
        with np.load(tmp_path / "one" / "jobs" / name / "predictions.npz") as a, \
                np.load(tmp_path / "two" / "jobs" / name / "predictions.npz") as b:
            for k in ("index", "pred", "prob", "train_idx"):
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}: {k}")
    for m in ("baseline", "ours"):
        assert one["methods"][m]["test_mean"] == two["methods"][m]["test_mean"]
    # each co-trained job was saved after the teacher of its seed (fit_job reads the teacher's answers)
    saved = {n: (tmp_path / "two" / "jobs" / n / "result.json").stat().st_mtime_ns
             for n in ("baseline__s0__fixed", "baseline__s1__fixed", "ours__s0__fixed", "ours__s1__fixed")}
    assert saved["baseline__s0__fixed"] < saved["ours__s0__fixed"] and saved["baseline__s1__fixed"] < saved["ours__s1__fixed"]


def test_aligned_channels_reach_the_features_and_name_the_section(small_folder, tmp_path, monkeypatch):
    trained = []
    real_fit = classifier.fit

    def spy(fs, *a, **kw):
        trained.append((kw["method"], fs.spec.features.channels, fs.x.shape))
        return real_fit(fs, *a, **kw)

    monkeypatch.setattr(classifier, "fit", spy)
    assert cd.mhomeges_spec("ours").features.channels == cd.ALIGNED_CHANNELS == ("DT", "XT", "YT", "ZT")
    assert cd.mhomeges_spec("baseline").features.channels == ("DT", "XT", "ZT")  # raw methods keep their own
    # an SNR channel is referenced to its session (participant and distance); without one, nothing is
    assert cd.mhomeges_spec("ours", ("DT", "ST")).features.snr_reference == "session"
    assert cd.mhomeges_spec("ours").features.snr_reference == "none"
    assert cd.mhomeges_spec("baseline", ("DT", "ST")).features.snr_reference == "none"
    from waveman.configio import ConfigError
    with pytest.raises(ConfigError, match="'QT' is unknown"):
        cd.cross_distance(small_folder, small_folder, tmp_path / "bad", train_distances=[1.2], test_distances=[3.0],
                          aligned_channels=["DT", "QT"], **FAST)
    assert not trained and not (tmp_path / "bad").exists()  # rejected before any reading or training
    docs = tmp_path / "results.md"
    for chans in (cd.ALIGNED_CHANNELS, ("DT", "XT", "ZT"), ("DT", "XT", "ZT", "ST")):
        res = cd.cross_distance(small_folder, small_folder, tmp_path / "-".join(chans), train_distances=[1.2],
                                test_distances=[3.0], holdout_users=["810"], docs=docs, **FAST, aligned_channels=chans)
        assert res["aligned_channels"] == list(chans)
        assert res["methods"]["ours"]["spec"]["features"]["channels"] == list(chans)
    assert [(m, c, s[1]) for m, c, s in trained] == [
        ("baseline", ("DT", "XT", "ZT"), 3), ("ours", cd.ALIGNED_CHANNELS, 4),
        ("baseline", ("DT", "XT", "ZT"), 3), ("ours", ("DT", "XT", "ZT"), 3),
        ("baseline", ("DT", "XT", "ZT"), 3), ("ours", ("DT", "XT", "ZT", "ST"), 4)]
    text = docs.read_text()
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_keep-trailing -->" in text
    assert "<!-- section:cross_distance_holdout-810_train1.2m_test3m_keep-trailing_channels-DT-XT-ZT -->" in text
    assert "aligned channels DT, XT, YT, ZT" in (tmp_path / "DT-XT-YT-ZT" / "report.md").read_text()
    # the SNR channel is referenced to its session, and the report says so
    assert res["methods"]["ours"]["spec"]["features"]["snr_reference"] == "session"
    assert "referenced to its session" in (tmp_path / "DT-XT-ZT-ST" / "report.md").read_text()


def test_the_depth_channel_of_an_aligned_gesture_sits_about_the_reference_distance(small_folder, tmp_path):
    from waveman.train.data import extract_features

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = open_dataset(cd.build_dataset(small_folder, small_folder, [1.2], [3.0], tmp_path, progress=False,
                                           keep_trailing=True))
    spec = cd.mhomeges_spec("ours")
    fs = extract_features(ds, spec, progress=False)
    yt = fs.x[fs.usable][:, spec.features.channels.index("YT")]  # (N, bins, time)
    lo, hi = spec.features.y_m
    centres = lo + (np.arange(spec.features.bins) + 0.5) * (hi - lo) / spec.features.bins
    depth = (yt.sum(2) * centres).sum(1) / yt.sum((1, 2))  # each instance's mean depth in the aligned view
    far = np.asarray(ds.meta["distance_m"])[fs.usable] == 3.0
    assert far.any() and (~far).any()
    # recorded 1.2 m and 3 m from the radar, both re-projected to the reference distance (1.5 m)
    assert np.all(np.abs(depth - spec.align.reference_distance_m) < 0.15)
