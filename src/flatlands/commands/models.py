"""``flatlands models``: list the shipped models, or add a trained run to the zoo."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flatlands.commands._common import POSITIVE_REAL
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.runner import load_summary
from flatlands.observation import CONDITIONINGS
from flatlands.zoo import (
    ShippedModel,
    describe,
    frame_default,
    fusion_model,
    render_card,
    ship_model,
    shipped_models,
    weights_megabytes,
)

SCORE_KEYS: tuple[str, ...] = ("iou", "umr", "f1", "mes")
"""Metrics recorded from an evaluate summary's first-sample block: what a robot gets from
one completion (for a deterministic method its only one)."""

SCORE_DECIMALS: int = 6
"""Decimals a shipped score keeps (the entries shipped before 2026-12-22 kept four)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "models", help="list the shipped models (or ship a trained run)",
        description="List the trained models that ship with flatlands: method, "
        "conditioning, working resolution, parameters, training data and steps, scores. A "
        "learned method given no --checkpoint uses the default one for its conditioning. "
        "'flatlands models ship RUN --id ID ...' adds a training run to the zoo "
        "(maintainers; see docs/models.md).",
    )
    parser.add_argument("action", nargs="?", choices=("list", "ship", "card"), default="list",
                        help="list (default), ship a run, or print the model card's "
                        "generated part (docs/models.md)")
    parser.add_argument("run", nargs="?", default=None,
                        help="ship: the training run or model folder")
    parser.add_argument("--id", default=None, help="ship: the model's id (its folder name)")
    parser.add_argument("--conditioning", choices=CONDITIONINGS, default=None,
                        help="ship: the conditioning it was trained for (default: the run's)")
    parser.add_argument("--data-description", default="", help="ship: the training data")
    parser.add_argument("--train-minutes", type=POSITIVE_REAL, default=None,
                        help="ship: wall time of the training")
    parser.add_argument("--rebuild", action="append", default=[], metavar="COMMAND",
                        help="ship: a command that rebuilds it (repeatable, in order)")
    parser.add_argument("--score", action="append", default=[], metavar="NAME=EVAL[@BASE]",
                        help="ship: a score from a flatlands evaluate output folder, with "
                        "All-Floor's on the same observations after @ (repeatable), e.g. "
                        "'KTH (open)=evals/unet/kth-open@evals/all_floor/kth-open'")
    parser.add_argument("--member", action="append", default=[], metavar="RUN",
                        help="ship: an ensemble member (repeatable; instead of RUN)")
    parser.add_argument("--fp32", action="store_true", help="ship: keep float32 weights")
    parser.add_argument("--frame-default", action="store_true",
                        help="ship: the model of complete and demo without --method")
    parser.add_argument("--fusion-default", action="store_true",
                        help="ship: the model of its method on fused maps (fuse, e2e "
                        "--trajectory) without --checkpoint, e.g. one trained on multi-view "
                        "evidence")
    parser.add_argument("--not-default", action="store_true",
                        help="ship: do not make it the default of its method and conditioning")
    parser.set_defaults(func=run, _parser=parser)


SHIP_OPTIONS: tuple[str, ...] = ("run", "id", "conditioning", "data_description",
                                 "train_minutes", "rebuild", "score", "member", "fp32",
                                 "frame_default", "fusion_default", "not_default")
"""The arguments only ``models ship`` reads."""


def run(args: argparse.Namespace) -> int:
    if args.action == "ship":
        return _ship(args)
    given = [name for name in SHIP_OPTIONS
             if getattr(args, name) not in (None, False, [], "")]
    if given:
        shown = "RUN" if given[0] == "run" else f"--{given[0].replace('_', '-')}"
        args._parser.error(f"{shown} is for 'models ship', not 'models {args.action}'")
    if args.action == "card":
        print(render_card(shipped_models()))
        return 0
    models = shipped_models()
    if not models:
        print("no shipped models")
        return 0
    frame = frame_default()
    fused = {getattr(fusion_model(model.method), "id", None) for model in models}
    for model in models:
        print(describe(model) + (" [complete/demo default]" if model == frame else "")
              + (" [fuse default]" if model.id in fused else ""))
    print(f"{len(models)} models, {weights_megabytes():.1f} MB of weights")
    return 0


def _fidelity(folder: str) -> tuple[dict[str, float], int]:
    """The first sample's IoU, UMR, F1 and MES of an evaluation; with K > 1 samples also
    ``iou_best``, the oracle best-of-K IoU (the paper's fidelity convention)."""
    summary = load_summary(folder)
    first = summary["first_sample"]

    def mean(block: dict[str, Any], key: str) -> float | None:
        value = block.get(key, [None])[0]
        return None if value is None or value != value else float(value)  # NaN

    values = {key: mean(first, key) for key in SCORE_KEYS}
    if int(summary.get("samples", 1)) > 1:
        best = summary["fidelity"]["ID"] if summary["n_id"] else summary["fidelity"]["OOD"]
        values["iou_best"] = mean(best, "iou")
    return {key: value for key, value in values.items() if value is not None}, int(summary["n"])


def _scores(items: list[str]) -> dict[str, dict[str, float]]:
    """``NAME=EVAL[@BASELINE]`` items -> scores; with a baseline (All-Floor's evaluation
    on the same observations) also ``all_floor_iou`` and ``error_removed`` =
    1 - (1 - IoU) / (1 - IoU_all_floor), from the IoUs as evaluated; each value is stored
    to :data:`SCORE_DECIMALS` decimals, so the card's three-decimal cells round the value
    once (a four-decimal 0.7765 shows as 0.776 where the evaluation's 0.77653 is 0.777)."""
    scores: dict[str, dict[str, float]] = {}
    for item in items:
        name, sep, folders = item.partition("=")
        if not sep or not name:
            raise FlatLandsDataError(f"--score {item}", "is not NAME=EVAL_FOLDER[@BASELINE]")
        folder, _, baseline = folders.partition("@")
        values, count = _fidelity(folder)
        if baseline:
            base, base_count = _fidelity(baseline)
            if base_count != count:
                raise FlatLandsDataError(f"--score {item}", f"the baseline scored {base_count} "
                                         f"observations, the model {count}")
            values["all_floor_iou"] = base["iou"]
            values["error_removed"] = 1 - (1 - values["iou"]) / (1 - base["iou"])
        scores[name] = {**{key: round(value, SCORE_DECIMALS) for key, value in values.items()},
                        "n": count}
    return scores


def _ship(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    if not args.id or (args.run is None) == (not args.member):
        parser.error("ship needs --id and exactly one of RUN and --member")
    from flatlands.inference.model_folder import read_config

    config = read_config(args.member[0] if args.member else args.run)
    train = config.get("train") or {}
    method = "lama_ensemble" if args.member else str(config["method"])
    entry = ShippedModel(
        id=args.id, method=method,
        conditioning=args.conditioning or train.get("conditioning", "paper"),
        resolution=int(config["resolution"]), parameters=0, dtype="",
        data=args.data_description, steps=int(config.get("step") or train.get("steps", 0)),
        train_minutes=args.train_minutes, rebuild=tuple(args.rebuild),
        scores=_scores(args.score), default=not args.not_default)
    shipped = ship_model(args.run, entry, fp16=not args.fp32,
                         members=[Path(member) for member in args.member],
                         frame_default=args.frame_default,
                         fusion_default=args.fusion_default)
    print(describe(shipped))
    return 0
