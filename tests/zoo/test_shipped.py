"""The models that ship in the package: each loads by name with the configuration its card
entry states and keeps the evidence exactly; the card (docs/models.md) is the index's; and
its figures are recomputable (the first KTH maps, rebuilt and scored here)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flatlands import zoo
from flatlands.cli import main
from flatlands.inference.model_folder import load_model, read_config
from flatlands.methods import create_method
from flatlands.methods.registry import shipped_checkpoint

CARD = Path(__file__).resolve().parents[2] / "docs" / "models.md"
KTH = Path(__file__).resolve().parents[3] / "shared" / "data" / "real_maps" / "kth"
KTH_SUBSET = "KTH first 2 maps"
"""The card's score that this test recomputes: the first two KTH maps by name."""

SHIPPED = zoo.shipped_models()


def test_the_card_is_the_index():
    text = CARD.read_text(encoding="utf-8")
    start, end = text.index(zoo.CARD_BEGIN), text.index(zoo.CARD_END) + len(zoo.CARD_END)
    assert text[start:end] == zoo.render_card(SHIPPED), "run: flatlands models card"


def test_the_shipped_weights_fit_the_budget():
    assert zoo.weights_megabytes() <= 60.0


@pytest.mark.parametrize("model", SHIPPED, ids=[m.id for m in SHIPPED])
def test_a_shipped_model_loads_by_name_as_its_card_says(model):
    folders = sorted(model.folder.glob("member_*")) or [model.folder]
    parameters = 0
    for folder in folders:
        loaded = load_model(folder)
        config = read_config(folder)
        assert loaded.resolution == model.resolution and config["dtype"] == model.dtype
        assert (config.get("train") or {}).get("conditioning", "paper") == model.conditioning
        parameters += sum(p.numel() for m in loaded.modules.values() for p in m.parameters())
    assert parameters == model.parameters
    method = create_method(model.method, model.folder)
    rng = np.random.default_rng(0)
    observed_floor = rng.random((2, 256, 256)) < 0.3
    unobserved = rng.random((2, 256, 256)) < 0.6
    observed_floor &= ~unobserved
    samples = method.complete(observed_floor, unobserved, 2, [1, 2])
    for i in range(2):
        assert np.array_equal(samples[i][:, ~unobserved[i]],
                              np.broadcast_to(observed_floor[i][~unobserved[i]],
                                              (2, int((~unobserved[i]).sum()))))
    if model.default:
        assert shipped_checkpoint(model.method, model.conditioning) == model.folder


@pytest.mark.skipif(not KTH.is_dir(), reason=f"the KTH maps are not at {KTH}")
@pytest.mark.parametrize("model", [m for m in SHIPPED if KTH_SUBSET + " (open)" in m.scores],
                         ids=lambda m: m.id)
def test_the_cards_kth_figures_are_recomputed(model, tmp_path):
    subset = tmp_path / "kth"
    subset.mkdir()
    for yaml in sorted(KTH.glob("*.yaml"))[:2]:
        for path in (yaml, yaml.with_suffix(".png")):
            (subset / path.name).symlink_to(path)
    data = tmp_path / "data"
    assert main(["build", "--from", "rosmap", str(subset), "--source-name", "KTH",
                 "--ood-source", "KTH", "--out", str(data), "--quiet"]) == 0
    for method, checkpoint, key in ((model.method, str(model.folder), model.id),
                                    ("all_floor", None, "all_floor")):
        out = tmp_path / key
        argv = ["evaluate", "--data", str(data), "--split", "all", "--method", method,
                "--conditioning", "open", "--out", str(out), "--quiet"]
        assert main(argv + (["--checkpoint", checkpoint] if checkpoint else [])) == 0
        summary = json.loads((out / "summary.json").read_text())
        iou = summary["fidelity"]["OOD"]["iou"][0]
        expected = (model.scores[KTH_SUBSET + " (open)"]["iou"] if key == model.id
                    else model.scores[KTH_SUBSET + " (open)"]["all_floor_iou"])
        assert iou == pytest.approx(expected, abs=0.005)
