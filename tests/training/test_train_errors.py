"""``flatlands train`` on a user's mistake: one line ``flatlands train: error: WHERE: RULE``
with exit status 2, never a traceback; and clean one-line warnings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.io.release import write_release
from flatlands.observation import Observation
from flatlands.training.config import MAX_SEED, TrainConfig
from flatlands.training.loop import build_objective
from flatlands.training.objective import get_objective, objective_names
from flatlands.training.objectives.masked_bce import PConvUNetObjective, UNetObjective

TINY_UNET = ("--model", "base_channels=4", "--model", "depth=2", "--model", "norm_groups=2")
"""A U-Net small enough to train two steps in a second."""

HELP_METHODS = ("unet", "pconv_unet", "lama", "lama_ensemble", "diffusion", "flow_matching",
                "fm_xattn", "fm_residual", "fm_residual_distilled")
"""The methods ``flatlands train --help`` lists as trainable."""


def _observation(obs_id: str, split: str, rng: np.random.Generator) -> Observation:
    size = 256
    valid = np.ones((size, size), dtype=bool)
    floor = np.zeros((size, size), dtype=bool)
    top, left = rng.integers(0, 64, 2)
    floor[top:top + 160, left:left + 160] = True
    seen = np.zeros((size, size), dtype=bool)
    seen[128:, 64:192] = True
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & seen,
                       unobserved=valid & ~seen, split=split, source="ScanNet")


def _release(root: Path, splits: dict[str, int]) -> Path:
    rng = np.random.default_rng(3)
    write_release([_observation(f"{split}{i}", split, rng)
                   for split, count in splits.items() for i in range(count)], root)
    return root


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    return _release(tmp_path_factory.mktemp("train_errors") / "release",
                    {"train": 4, "val": 2})


def _train(data: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--method", "unet", "--data", str(data), "--out", str(out), "--steps",
            "2", "--batch-size", "2", "--resolution", "16", "--quiet", *TINY_UNET, *extra]


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err.rstrip("\n")


# ----------------------------------------------------------------------------- --model


def test_an_unknown_model_field_names_the_flag_and_the_fields(release, tmp_path, capsys):
    status = main(_train(release, tmp_path / "run", "--model", "bogus=1"))
    assert status == 2
    assert _error_line(capsys) == (
        "flatlands train: error: --model bogus=1: UNetConfig has no field 'bogus' (fields: "
        "base_channels, depth, gradient_checkpointing, in_channels, norm_groups, out_channels)")
    assert not (tmp_path / "run").exists()


def test_an_unknown_field_of_a_recipe_objective_names_both_configs():
    problem = get_objective("lama").field_problem("typo", 1)
    assert problem.startswith("neither LamaConfig nor LamaRecipe has a field 'typo' (fields: ")
    assert "discriminator_lr_scale" in problem and "n_blocks" in problem


@pytest.mark.parametrize(("item", "rule"), [
    ('base_channels="abc"', 'base_channels must be an integer, got the string "abc"'),
    ("base_channels=abc", 'base_channels must be an integer, got the string "abc"'),
    ("depth=2.5", "depth must be an integer, got 2.5"),
    ("gradient_checkpointing=1", "gradient_checkpointing must be true or false, got 1"),
])
def test_a_model_value_of_the_wrong_type_names_the_key_and_the_type(release, tmp_path, capsys,
                                                                    item, rule):
    status = main(_train(release, tmp_path / "run", "--model", item))
    assert status == 2
    assert _error_line(capsys) == f"flatlands train: error: --model {item}: {rule}"


def test_field_types_follow_the_annotations():
    assert UNetObjective.field_problem("base_channels", 8) is None
    assert UNetObjective.field_problem("base_channels", True) == \
        "base_channels must be an integer, got true"
    assert get_objective("lama").field_problem("discriminator_lr_scale", 1) is None  # a number
    assert PConvUNetObjective.field_problem("widths", [8, 16]) is None
    assert PConvUNetObjective.field_problem("widths", [8, "x"]) == \
        'widths must be a list of integers, got [8, "x"]'
    assert get_objective("fm_residual").field_problem("mean", 3) == \
        "mean must be an object of UNetConfig fields, got 3"
    assert get_objective("diffusion").field_problem("timesteps", 10) is None  # a process field
    with pytest.raises(ValueError, match=r'^base_channels must be an integer, got the string "8"$'):
        build_objective(TrainConfig.cpu("unet", model={"base_channels": "8"}))


def test_a_model_item_without_a_value_is_named(release, tmp_path, capsys):
    assert main(_train(release, tmp_path / "run", "--model", "depth")) == 2
    assert _error_line(capsys) == "flatlands train: error: --model depth: not NAME=VALUE"


# ----------------------------------------------------------------------------- --method


def test_a_method_with_nothing_to_train_lists_what_train_accepts(release, tmp_path, capsys):
    accepted = (*objective_names(), "lama_ensemble")
    assert set(HELP_METHODS) <= set(accepted)  # every method the help lists, lama_ensemble too
    assert main(["train", "--method", "all_floor", "--data", str(release), "--out",
                 str(tmp_path / "run")]) == 2
    assert _error_line(capsys) == (
        "flatlands train: error: --method all_floor: all_floor is not a learned method, so "
        f"there is nothing to train (train accepts {', '.join(accepted)})")
    assert main(["train", "--method", "no_such", "--data", str(release), "--out",
                 str(tmp_path / "run")]) == 2
    assert _error_line(capsys) == ("flatlands train: error: --method no_such: unknown method "
                                   f"(train accepts {', '.join(accepted)})")


# ----------------------------------------------------------------------------- data


@pytest.mark.parametrize("workers", ["0", "1"])
@pytest.mark.parametrize("split", ["train", "val"])
def test_a_truncated_png_is_one_error_line_with_or_without_workers(tmp_path, capsys, split,
                                                                   workers):
    data = _release(tmp_path / "release", {"train": 4, "val": 2})
    png = sorted((data / ("validation" if split == "val" else split)).glob("*/floor_map.png"))[0]
    png.write_bytes(png.read_bytes()[:200])
    status = main(_train(data, tmp_path / "run", "--workers", workers, "--val-every", "1"))
    assert status == 2
    line = _error_line(capsys)
    assert line.startswith(f"flatlands train: error: {png}: not a readable PNG ("), line


def test_no_val_split_is_one_warning_line(tmp_path, capsys):
    data = _release(tmp_path / "release", {"train": 4})
    out = tmp_path / "run"
    assert main(_train(data, out, "--val-every", "1", "--workers", "0")) == 0
    err = capsys.readouterr().err
    assert err == (f"flatlands train: warning: {data}: no val split: training without "
                   f"validation, so {out / 'best'} is not written (the run's model is "
                   f"{out / 'last'})\n")
    assert (out / "last").is_dir() and not (out / "best").exists()


# ----------------------------------------------------------------------------- --seed


def test_the_largest_seed_trains_and_a_larger_one_is_refused(release, tmp_path, capsys):
    assert main(_train(release, tmp_path / "run", "--seed", str(MAX_SEED), "--workers",
                       "1")) == 0
    with pytest.raises(ValueError, match=r"^seed must be an integer in \[0, 2\*\*63 - 1\], got "
                                         r"18446744073709551616$"):
        TrainConfig.cpu("unet", seed=2**64)
    with pytest.raises(ValueError, match="seed must be"):
        TrainConfig.cpu("unet", seed=-1)
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:  # the flag's own bound (argparse)
        main(_train(release, tmp_path / "other", "--seed", "99999999999999999999"))
    err = capsys.readouterr().err
    assert info.value.code == 2 and "--seed" in err and "Traceback" not in err
