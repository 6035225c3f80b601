"""The evaluator's contract: predictions on disk, resumption, determinism, comparison."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.cli import main
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import PredictionSamples, method_source
from flatlands.io.release import write_release
from flatlands.io.store import pack_release
from flatlands.predictions import write_prediction

from .layouts import LAYOUTS, make_observation

TEST_IDS = sorted(layout[0] for layout in LAYOUTS if layout[1] == "test")


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "per_observation.csv").open() as stream:
        return list(csv.DictReader(stream))


def _run(*args: str) -> int:
    return main([*args, "--quiet"])


def test_predict_then_score_equals_direct_evaluation(release, tmp_path):
    pred, direct, scored = tmp_path / "pred", tmp_path / "direct", tmp_path / "scored"
    common = ["--data", str(release), "--samples", "3", "--seed", "7"]
    assert _run("predict", *common, "--method", "uniform_random", "--out", str(pred)) == 0
    files = sorted(p.stem for p in pred.glob("*.npz"))
    assert files == TEST_IDS
    with np.load(pred / "a1.npz") as archive:
        assert archive["samples"].dtype == np.bool_
        assert archive["samples"].shape == (3, 256, 256)
    assert _run("evaluate", *common, "--method", "uniform_random", "--out", str(direct)) == 0
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(scored)) == 0
    assert _rows(direct) == _rows(scored)


def test_bad_predictions_are_rejected_naming_the_observation(release, tmp_path, capsys):
    pred = tmp_path / "pred"
    for layout in LAYOUTS:
        obs = make_observation(layout)
        write_prediction(pred, obs.obs_id, (obs.observed_floor | obs.unobserved)[None])
    broken = make_observation(LAYOUTS[1])
    samples = (broken.observed_floor | broken.unobserved)[None].copy()
    samples[0, ~broken.unobserved] = ~samples[0, ~broken.unobserved]  # flip observed cells
    write_prediction(pred, broken.obs_id, samples)
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "out")) == 2
    message = capsys.readouterr().err
    assert "a2" in message and "observed evidence" in message

    np.savez(pred / "a2.npz", samples=np.zeros((2, 128, 128), dtype=bool))
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "out2")) == 2
    assert "a2" in capsys.readouterr().err

    np.savez(pred / "a2.npz", completions=np.zeros((2, 256, 256), dtype=bool))
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "out_name")) == 2
    message = capsys.readouterr().err
    assert message.rstrip().endswith(
        f"{pred / 'a2.npz'} (observation a2): npz has no array named 'samples'")
    assert message.count("a2.npz") == 1

    (pred / "a2.npz").unlink()
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "out3")) == 2
    assert "missing prediction file" in capsys.readouterr().err

    for index, content in enumerate([b"", b"PK\x03\x04 truncated", b"\x00" * 64]):
        (pred / "a2.npz").write_bytes(content)  # empty (numpy: EOFError), broken zip, garbage
        assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                    "--out", str(tmp_path / f"out_bad{index}")) == 2
        message = capsys.readouterr().err
        assert "a2" in message and "unreadable npz" in message and "Traceback" not in message


def test_rerun_resumes_finished_batches_and_gives_identical_results(release, tmp_path):
    out = tmp_path / "run"
    source = method_source("uniform_random", None, samples=2, seed=3)
    first = evaluate(release, source, out, batch_size=2, progress=False)
    first_rows = _rows(out)
    parts = sorted((out / "parts").glob("part_*.json"))
    assert len(parts) == 3  # 6 test observations in batches of 2

    calls = []
    original = source.method.predict

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    source.method.predict = counting
    parts[1].unlink()  # as if the run had been killed before this batch finished
    second = evaluate(release, source, out, batch_size=2, progress=False)
    assert len(calls) == 1  # only the missing batch was recomputed
    assert _rows(out) == first_rows
    assert second["fidelity"] == first["fidelity"]


def test_results_do_not_depend_on_batch_size(release, tmp_path):
    source = method_source("uniform_random", None, samples=2, seed=11)
    evaluate(release, source, tmp_path / "b1", batch_size=1, progress=False)
    evaluate(release, source, tmp_path / "b5", batch_size=5, progress=False)
    assert _rows(tmp_path / "b1") == _rows(tmp_path / "b5")
    other = method_source("uniform_random", None, samples=2, seed=12)
    evaluate(release, other, tmp_path / "s12", batch_size=5, progress=False)
    assert _rows(tmp_path / "s12") != _rows(tmp_path / "b5")


def test_predictions_into_a_folder_of_other_settings_are_refused_with_the_way_out(
        release, tmp_path, capsys):
    pred = tmp_path / "pred"
    assert _run("predict", "--data", str(release), "--method", "all_floor", "--out",
                str(pred)) == 0
    assert _run("predict", "--data", str(release), "--method", "uniform_random", "-K", "2",
                "--out", str(pred)) == 2
    assert capsys.readouterr().err.rstrip().endswith(
        f"{pred / 'predictions.json'}: written with other settings (method, samples); write "
        "to another --out, or remove the folder to start again")


def test_rerun_with_other_settings_is_refused(release, tmp_path):
    out = tmp_path / "run"
    evaluate(release, method_source("all_floor", None, 1, 0), out, progress=False)
    with pytest.raises(FlatLandsDataError, match="other settings"):
        evaluate(release, method_source("all_obstacle", None, 1, 0), out, progress=False)
    summary = evaluate(release, method_source("all_obstacle", None, 1, 0), out,
                       overwrite=True, progress=False)
    assert summary["method"] == "all_obstacle"


def _tiny_unet(folder: Path) -> Path:
    from flatlands.training.checkpoint import save_model
    from flatlands.training.objectives.masked_bce import UNetObjective

    objective = UNetObjective.from_saved(dict(base_channels=4, depth=2, norm_groups=2))
    return save_model(folder, objective, objective.build_modules(), resolution=32)


def test_a_checkpoint_typed_relative_or_absolute_is_one_run(release, tmp_path, monkeypatch):
    """``runs/x`` and its absolute path name the same checkpoint, so a resumed run is not
    refused as "other settings", and run.json records the absolute path; another folder
    is still refused."""
    monkeypatch.chdir(tmp_path)
    folder = _tiny_unet(tmp_path / "runs" / "unet")
    out = tmp_path / "eval"
    evaluate(release, method_source("unet", "runs/unet", 1, 0), out, progress=False)
    recorded = json.loads((out / "run.json").read_text())["checkpoint"]
    assert recorded == str(folder.resolve())
    # as an earlier version wrote it: the folder as typed
    run = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({**run, "checkpoint": "runs/unet"}))
    evaluate(release, method_source("unet", str(folder.resolve()), 1, 0), out, progress=False)
    other = _tiny_unet(tmp_path / "runs" / "other")
    with pytest.raises(FlatLandsDataError, match=r"other settings \(checkpoint\)"):
        evaluate(release, method_source("unet", str(other), 1, 0), out, progress=False)


def test_limit_split_and_compare(release, tmp_path, capsys):
    floor, noise = tmp_path / "floor", tmp_path / "noise"
    assert _run("evaluate", "--data", str(release), "--method", "all_floor", "--limit", "4",
                "--out", str(floor)) == 0
    assert len(_rows(floor)) == 4
    assert _run("evaluate", "--data", str(release), "--method", "uniform_random", "-K", "4",
                "--split", "all", "--out", str(noise)) == 0
    assert {row["split"] for row in _rows(noise)} == {"test", "train"}
    capsys.readouterr()
    assert main(["evaluate", "--compare", str(floor), str(noise), "--out",
                 str(tmp_path / "cmp")]) == 0
    text = (tmp_path / "cmp" / "tables.md").read_text()
    assert text.strip() == capsys.readouterr().out.strip()
    fidelity = [line for line in text.splitlines() if line.startswith("| all_floor | 1 |")]
    assert fidelity, "all_floor row missing"
    # 4 test observations against every one of both splits: the table says so
    assert (f"> Rows scored on other observations than all_floor ({floor}): uniform_random "
            f"({noise}). Their means are not directly comparable.") in text
    same = tmp_path / "floor_again"
    assert _run("evaluate", "--data", str(release), "--method", "all_obstacle", "--limit", "4",
                "--out", str(same)) == 0
    assert main(["evaluate", "--compare", str(floor), str(same)]) == 0
    assert "not directly comparable" not in capsys.readouterr().out
    combined = json.loads((tmp_path / "cmp" / "summary.json").read_text())
    assert [s["method"] for s in combined] == ["all_floor", "uniform_random"]
    # K-sensitivity of the K = 4 method is non-decreasing in k.
    curve = [mean for mean, _ in combined[1]["k_sensitivity"]["ID"]]
    assert curve == sorted(curve) and len(curve) == 4


def test_prediction_source_checks_k_consistency(release, tmp_path):
    pred = tmp_path / "pred"
    for index, layout in enumerate(LAYOUTS):
        obs = make_observation(layout)
        k = 2 if index == 0 else 3
        write_prediction(pred, obs.obs_id, np.repeat(obs.observed_floor[None], k, axis=0))
    with pytest.raises(FlatLandsDataError, match=r"samples, expected K = [23] like the others"):
        evaluate(release, PredictionSamples(pred), tmp_path / "out", progress=False)


def test_invalid_observation_stops_or_is_skipped(tmp_path, capsys):
    root = tmp_path / "release"
    write_release([make_observation(layout) for layout in LAYOUTS], root)
    broken = next(root.rglob("obs_a3")) / "unobserved.png"
    pixels = np.array(Image.open(broken))
    pixels[0, 0] = 128  # a non-binary value
    Image.fromarray(pixels).save(broken)
    assert _run("evaluate", "--data", str(root), "--method", "all_floor",
                "--out", str(tmp_path / "stop")) == 2
    message = capsys.readouterr().err
    assert str(broken) in message
    assert _run("evaluate", "--data", str(root), "--method", "all_floor", "--skip-invalid",
                "--out", str(tmp_path / "skip")) == 0
    assert "1 invalid observations skipped" in capsys.readouterr().out
    assert sorted(row["obs_id"] for row in _rows(tmp_path / "skip")) == [
        obs_id for obs_id in TEST_IDS if obs_id != "a3"]
    summary = json.loads((tmp_path / "skip" / "summary.json").read_text())
    assert summary["skipped_invalid"] == 1 and summary["n"] == len(TEST_IDS) - 1
    # a second bad observation, this one missing a PNG (dropped while listing): both count
    (next(root.rglob("obs_a1")) / "floor_map.png").unlink()
    assert _run("evaluate", "--data", str(root), "--method", "all_floor", "--skip-invalid",
                "--out", str(tmp_path / "skip2")) == 0
    assert "2 invalid observations skipped" in capsys.readouterr().out
    summary = json.loads((tmp_path / "skip2" / "summary.json").read_text())
    assert summary["skipped_invalid"] == 2 and summary["n"] == len(TEST_IDS) - 2
    assert _run("predict", "--data", str(root), "--method", "all_floor", "--skip-invalid",
                "--out", str(tmp_path / "pred")) == 0
    assert "2 invalid skipped" in capsys.readouterr().out


def test_packed_store_scores_like_the_release(release, tmp_path):
    store = tmp_path / "store"
    pack_release(release, store, progress=False)
    source = method_source("uniform_random", None, samples=4, seed=5)
    evaluate(release, source, tmp_path / "from_release", progress=False)
    summary = evaluate(store, source, tmp_path / "from_store", progress=False)
    assert _rows(tmp_path / "from_release") == _rows(tmp_path / "from_store")
    # Bernoulli(0.5) with K = 4: E[p (1 - p)] = (1 - 1/K) / 4 = 0.1875 on every cell.
    assert summary["stochastic"]["ID"]["var"][0] == pytest.approx(0.1875, abs=0.002)


def test_every_scores_an_evenly_spread_subset_and_limit_cuts_it(release, tmp_path):
    everything = _rows_of(release, tmp_path / "all", [])
    ids = [row["obs_id"] for row in everything]
    assert [row["obs_id"] for row in _rows_of(release, tmp_path / "e2", ["--every", "2"])] == (
        ids[::2])
    assert [row["obs_id"] for row in _rows_of(release, tmp_path / "e2l",
                                              ["--every", "2", "--limit", "2"])] == ids[::2][:2]
    assert json.loads((tmp_path / "e2" / "run.json").read_text())["every"] == 2
    assert "every" not in json.loads((tmp_path / "all" / "run.json").read_text())
    pred = tmp_path / "pred"
    assert _run("predict", "--data", str(release), "--split", "all", "--method", "all_floor",
                "--every", "3", "--out", str(pred)) == 0
    assert sorted(p.stem for p in pred.glob("*.npz")) == sorted(ids[::3])


def _rows_of(release: Path, out: Path, extra: list[str]) -> list[dict[str, str]]:
    assert _run("evaluate", "--data", str(release), "--split", "all", "--method", "all_floor",
                "--out", str(out), *extra) == 0
    return _rows(out)


@pytest.mark.parametrize("trained, scored, noted", [("open", "paper", True),
                                                    ("open", "open", False),
                                                    (None, "open", False)])
def test_a_model_scored_in_another_conditioning_than_its_training_is_noted(
        trained, scored, noted, tmp_path, capsys):
    from flatlands.training.checkpoint import save_model
    from flatlands.training.config import TrainConfig
    from flatlands.training.objectives.masked_bce import UNetObjective

    objective = UNetObjective.from_saved(dict(base_channels=4, depth=2, norm_groups=2))
    config = None if trained is None else TrainConfig(method="unet", conditioning=trained)
    folder = save_model(tmp_path / "model", objective, objective.build_modules(),
                        resolution=32, train_config=config)
    method_source("unet", str(folder), 1, 0, conditioning=scored)
    note = (f"note: {folder} was trained for the open conditioning and is scored in the paper "
            "conditioning (--conditioning open matches its training)")
    assert (note in capsys.readouterr().err) == noted


def test_data_replaced_under_the_same_path_is_not_resumed_as_the_old(release, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(release, data)
    out = tmp_path / "run"
    evaluate(data, method_source("all_floor", None, 1, 0), out, progress=False)
    # a run.json from before the fingerprint still resumes
    run = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({k: v for k, v in run.items() if k != "scored"}))
    evaluate(data, method_source("all_floor", None, 1, 0), out, progress=False)
    # the same path now holding other observations (one fewer): refused, saying why
    victim = next(path for path in sorted((data / "test").iterdir()) if path.is_dir())
    shutil.rmtree(victim)
    with pytest.raises(FlatLandsDataError, match=r"other settings \(scored observations "
                                                 r"\(the data changed\)\)"):
        evaluate(data, method_source("all_floor", None, 1, 0), out, progress=False)
