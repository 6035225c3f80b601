"""Recompute the model card's scores of the shipped models.

For each shipped model (or ``--model ID``) and each data set given, in both conditionings,
``flatlands evaluate`` scores the model and All-Floor on the same observations; the table
prints each IoU beside the card's (``docs/models.md``, from the zoo index) and the share of
All-Floor's error (1 - IoU) the model removes. Evaluations are resumable folders under
``--out``.

Run::

    python benchmarks/bench_zoo.py --out evals/zoo \\
        --data "procedural test=store_proc:test" --data "KTH=data/kth:all" \\
        --data "IPA eval half=data/ipa:test"

``NAME=PATH:SPLIT``: the card's score name, the data, the split (``all`` for every split).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flatlands import zoo
from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.observation import CONDITIONINGS


def _data_sets(items: list[str]) -> list[tuple[str, str, str | None]]:
    sets = []
    for item in items:
        name, _, rest = item.partition("=")
        path, _, split = rest.rpartition(":")
        if not name or not path:
            raise SystemExit(f"--data {item!r} is not NAME=PATH:SPLIT")
        sets.append((name, path, None if split == "all" else split))
    return sets


def _iou(summary: dict) -> float:
    block = summary["fidelity"]["ID"] if summary["n_id"] else summary["fidelity"]["OOD"]
    return float(block["iou"][0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", action="append", required=True, metavar="NAME=PATH:SPLIT")
    parser.add_argument("--model", default=None, help="one shipped model id (default: all)")
    parser.add_argument("--samples", "-K", type=int, default=4, help="K for samplers")
    parser.add_argument("--out", required=True, help="folder of the evaluations")
    args = parser.parse_args()
    models = [zoo.model_by_id(args.model)] if args.model else zoo.shipped_models()
    out = Path(args.out)
    print("| model | scored on | N | All-Floor IoU | IoU | card IoU | error removed |")
    print("|---|---|---|---|---|---|---|")
    for model in models:
        for name, path, split in _data_sets(args.data):
            for conditioning in CONDITIONINGS:
                key = f"{name} ({conditioning})"
                options = dict(split=split, progress=False)
                baseline = evaluate(path, method_source("all_floor", None, 1, 0, conditioning),
                                    out / "all_floor" / f"{name}-{conditioning}", **options)
                source = method_source(model.method, str(model.folder), args.samples, 0,
                                       conditioning)
                summary = evaluate(path, source, out / model.id / f"{name}-{conditioning}",
                                   **options)
                iou, base = _iou(summary), _iou(baseline)
                card = model.scores.get(key, {}).get("iou")
                card_text = "–" if card is None else f"{card:.3f}"
                print(f"| {model.id} | {key} | {summary['n']} | {base:.3f} | {iou:.3f} | "
                      f"{card_text} | {1 - (1 - iou) / (1 - base):.1%} |")


if __name__ == "__main__":
    main()
