"""``flatlands train``: train a learned method (resumable; DDP under ``torchrun``)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from flatlands.commands._common import (
    COUNT,
    POSITIVE_INT,
    POSITIVE_REAL,
    SEED,
    add_conditioning_argument,
    device,
)
from flatlands.errors import FlatLandsDataError
from flatlands.io.data import open_combined, parse_weighted
from flatlands.methods.lama_ensemble import MEMBER_METHOD, MEMBER_SEEDS
from flatlands.methods.registry import method_classes
from flatlands.training import TrainingWarning
from flatlands.training.config import TrainConfig
from flatlands.training.loop import build_objective, train
from flatlands.training.objective import Objective, get_objective, objective_names
from flatlands.workflows.ensemble import ENSEMBLE_METHOD, train_ensemble
from flatlands.zoo import default_model

MEAN_MODEL_FIELD = "mean_model"
"""The model field of a residual sampler that names its mean U-Net."""
TEACHER_FIELD = "teacher"
"""The model field of a distilled sampler that names its teacher."""

_OVERRIDES: dict[str, str] = {
    "steps": "steps", "batch_size": "batch_size", "resolution": "resolution", "seed": "seed",
    "lr": "lr", "val_every": "val_every", "checkpoint_every": "checkpoint_every",
    "workers": "num_workers", "log_every": "log_every", "val_batches": "val_batches",
    "conditioning": "conditioning",
}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train", help="train a learned method (unet, pconv_unet, lama, lama_ensemble, "
        "diffusion, flow_matching, fm_xattn, fm_residual, fm_residual_distilled)",
        description="Train a learned completion method on the train split of a release or "
        "packed store, validating on its val split by micro-IoU. Writes RUN/last (resumable), "
        "RUN/best and RUN/log.jsonl; rerunning the same command resumes. lama_ensemble trains "
        f"four LaMa members (seeds {', '.join(map(str, MEMBER_SEEDS))}) into RUN/member_SEED. "
        "For several GPUs: torchrun --nproc_per_node G --no-python flatlands train ...",
    )
    parser.add_argument("--method", required=True,
                        help="unet, pconv_unet, lama, lama_ensemble, diffusion, flow_matching, "
                        "fm_xattn, fm_residual (flow matching of the residual around a U-Net: "
                        "--model mean_model=FOLDER or a shipped id, default the shipped unet "
                        "of the conditioning), fm_residual_distilled (fm_residual distilled "
                        "into 2 Euler steps: --model teacher=FOLDER or a shipped id, default "
                        "the shipped fm_residual of the conditioning)")
    parser.add_argument("--data", required=True, action="append", metavar="DATA[*N]",
                        help="release folder, zip or packed store; repeat the flag to train "
                        "on several (DATA*N counts one N times, e.g. a small real set)")
    parser.add_argument("--preset", choices=("cpu", "paper"), default="cpu",
                        help="cpu: 64 x 64, small widths, few thousand steps; paper: 256 x 256, "
                        "batch 64, 300k steps (default: cpu)")
    parser.add_argument("--out", required=True, help="run folder RUN")
    parser.add_argument("--steps", type=POSITIVE_INT, default=None, help="optimisation steps")
    parser.add_argument("--batch-size", type=POSITIVE_INT, default=None, help="global batch size")
    parser.add_argument("--resolution", type=POSITIVE_INT, default=None,
                        help="training resolution (a divisor of 256)")
    parser.add_argument("--seed", type=SEED, default=None, help="seed (default 42)")
    parser.add_argument("--lr", type=POSITIVE_REAL, default=None, help="AdamW learning rate")
    parser.add_argument("--val-every", type=COUNT, default=None,
                        help="validate every N steps (0: never)")
    parser.add_argument("--val-batches", type=POSITIVE_INT, default=None,
                        help="validation batches (default: preset)")
    parser.add_argument("--log-every", type=POSITIVE_INT, default=None, help="log every N steps")
    parser.add_argument("--checkpoint-every", type=POSITIVE_INT, default=None,
                        help="write RUN/last every N steps")
    parser.add_argument("--workers", type=COUNT, default=None, help="DataLoader workers")
    parser.add_argument("--model", action="append", default=[], metavar="NAME=VALUE",
                        help="override a network or training-recipe field, e.g. "
                        "discriminator_lr_scale=0.1 "
                        "(value read as JSON, else as a string; repeatable)")
    parser.add_argument("--device", type=device, default=None,
                        help="cpu, cuda, cuda:1 (default: auto)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_conditioning_argument(parser, default=None)
    parser.set_defaults(func=run, _parser=parser)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {field: getattr(args, option) for option, field in _OVERRIDES.items()
            if getattr(args, option) is not None}


def model_overrides(items: list[str]) -> dict[str, Any]:
    """``["name=value", ...]`` -> ``{name: value}`` with values parsed as JSON when they can be.

    Raises:
        ValueError: an item without ``=``.
    """
    values: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--model {item!r} is not NAME=VALUE")
        try:
            values[name] = json.loads(text)
        except json.JSONDecodeError:
            values[name] = text
    return values


def check_method(method: str) -> None:
    """Raise unless ``flatlands train`` can train ``method`` (a registered objective or
    lama_ensemble).

    Raises:
        FlatLandsDataError: at ``--method NAME``, naming the methods train accepts.
    """
    accepted = (*objective_names(), ENSEMBLE_METHOD)
    if method in accepted:
        return
    listed = f"train accepts {', '.join(accepted)}"
    if method in method_classes():
        raise FlatLandsDataError(f"--method {method}", f"{method} is not a learned method, so "
                                 f"there is nothing to train ({listed})")
    raise FlatLandsDataError(f"--method {method}", f"unknown method ({listed})")


def check_model_items(objective_class: type[Objective], items: list[str]) -> None:
    """Raise unless every ``--model NAME=VALUE`` names a field of the objective's configs
    with a value of its type (the configs check the value's range when built).

    Raises:
        FlatLandsDataError: at the first bad ``--model NAME=VALUE``.
    """
    for item in items:
        try:
            ((name, value),) = model_overrides([item]).items()
        except ValueError:
            raise FlatLandsDataError(f"--model {item}", "not NAME=VALUE") from None
        problem = objective_class.field_problem(name, value)
        if problem is not None:
            raise FlatLandsDataError(f"--model {item}", problem)


def resolve_reference(value: str, conditioning: str, field: str = MEAN_MODEL_FIELD,
                      family: str = "unet") -> str:
    """A model another one is trained from (a residual sampler's mean U-Net, a distilled
    sampler's teacher): ``value`` as given (a model folder or a shipped model id), or with
    ``value`` empty the id of the shipped ``family`` model of ``conditioning``.

    Raises:
        ValueError: no value and no shipped model of the family for the conditioning.
    """
    if value:
        return value
    shipped = default_model(family, conditioning)
    if shipped is None:
        raise ValueError(f"no shipped {family} for the {conditioning} conditioning: give it "
                         f"as --model {field}=FOLDER")
    return shipped.id


def _data(items: list[str]) -> Any:
    """One path as given (each split opened on its own), or several combined."""
    if len(items) == 1 and parse_weighted(items[0])[1] == 1:
        return items[0]
    return open_combined(items)


def _is_main_process() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


def _train_one(config: TrainConfig, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    if _is_main_process():
        print(f"training {config.method} into {out}\n{config}", flush=True)
    summary = train(config, _data(args.data), out, progress=not args.quiet, device=args.device)
    if _is_main_process():
        print(json.dumps({key: summary[key] for key in
                          ("steps", "start_step", "best_step", "best_val_micro_iou",
                           "val_micro_iou", "seconds", "obs_per_s")}), flush=True)
    return summary


@contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """A :class:`~flatlands.training.TrainingWarning` printed as one line on stderr
    (``flatlands train: warning: ...``), without Python's source line; others as usual."""
    show = warnings.showwarning

    def show_line(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, TrainingWarning):
            print(f"flatlands train: warning: {message}", file=sys.stderr, flush=True)
        else:
            show(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.showwarning = show_line
        yield


def run(args: argparse.Namespace) -> int:
    with _warnings_as_lines():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    overrides = _overrides(args)
    check_method(args.method)
    ensemble = args.method == ENSEMBLE_METHOD
    if ensemble and "seed" in overrides:
        parser.error(f"{ENSEMBLE_METHOD} trains members with seeds "
                     f"{', '.join(map(str, MEMBER_SEEDS))}; drop --seed")
    method = MEMBER_METHOD if ensemble else args.method
    check_model_items(get_objective(method), args.model)
    try:
        config = TrainConfig.preset(args.preset, method, **overrides)
        if args.model:
            config = config.replace(model={**config.model, **model_overrides(args.model)})
        for field, family in ((MEAN_MODEL_FIELD, "unet"), (TEACHER_FIELD, "fm_residual")):
            if field in config.model:
                chosen = resolve_reference(str(config.model[field]), config.conditioning,
                                           field, family)
                config = config.replace(model={**config.model, field: chosen})
        if args.model or MEAN_MODEL_FIELD in config.model or TEACHER_FIELD in config.model:
            objective = build_objective(config)  # an unknown or bad field fails here, named
            if MEAN_MODEL_FIELD in config.model:
                objective.mean_state()  # and a mean model that is no fitting U-Net
            if TEACHER_FIELD in config.model:
                objective.teacher_network()  # and a teacher that is no fitting fm_residual
    except (KeyError, ValueError, TypeError) as error:
        parser.error(str(error).strip("'\""))
    if not ensemble:
        _train_one(config, args, Path(args.out))
        return 0
    train_ensemble(config, _data(args.data), args.out,
                   lambda member, folder: _train_one(member, args, folder))
    return 0
