"""The report's figures: colours and binning against hand-worked cases, every figure written
as a PNG that opens, and the camera marker present on every map panel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image
from scipy import ndimage

from flatlands.methods import method_classes
from flatlands.report import figures
from flatlands.report.figures import (
    GalleryRow,
    binned_mean,
    boundary_variance,
    data_histograms,
    guidance_curve,
    k_sensitivity,
    map_image,
    method_colours,
    multi_solution_panel,
    probability_calibration,
    qualitative_grid,
    reliability_curve,
    sample_strip,
    tier_counts,
    tier_proportions,
    variance_map,
)

DPI = 60
SIZE = 256
NAN = float("nan")


def rect(rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
    mask = np.zeros((SIZE, SIZE), dtype=bool)
    mask[rows[0]:rows[1], cols[0]:cols[1]] = True
    return mask


# V: a big rectangle; F*: a room holding the camera cell (192, 128); O: a patch around it.
VALID = rect((20, 250), (10, 246))
FLOOR = rect((60, 230), (40, 210))
OBSERVED = rect((140, 230), (90, 170)) & VALID
OBSERVED_FLOOR = FLOOR & OBSERVED
UNOBSERVED = VALID & ~OBSERVED


def opened(path) -> Image.Image:
    assert path.exists() and path.stat().st_size > 1000
    image = Image.open(path)
    image.load()
    return image.convert("RGB")


def camera_yellow(image: Image.Image) -> np.ndarray:
    """bool (H, W): pixels close to the camera marker's #ffd700."""
    rgb = np.asarray(image, dtype=np.int32)
    return ((np.abs(rgb[..., 0] - 255) <= 30) & (np.abs(rgb[..., 1] - 215) <= 30)
            & (rgb[..., 2] <= 70))


def colour_pixels(image: Image.Image, hex_colour: str, tolerance: int = 10) -> int:
    """Pixels within ``tolerance`` (per channel) of ``hex_colour``."""
    rgb = np.asarray(image, dtype=np.int32)
    target = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(rgb - target) <= tolerance).all(axis=-1).sum())


def yellow_blobs(image: Image.Image) -> int:
    return int(ndimage.label(camera_yellow(image))[1])


# --- map colours -----------------------------------------------------------------------------


def test_map_image_floor_view_colours_hand_picked_cells():
    image = map_image(FLOOR, VALID)
    assert image.shape == (SIZE, SIZE, 3) and image.dtype == np.float64
    assert tuple(image[100, 100]) == (1.0, 1.0, 1.0)             # floor
    assert tuple(image[30, 20]) == (0.15, 0.15, 0.15)            # valid, not floor
    assert tuple(image[5, 5]) == (0.55, 0.55, 0.55)              # outside V
    assert tuple(image[100, 248]) == (0.55, 0.55, 0.55)
    # without V nothing is grey
    assert tuple(map_image(FLOOR)[5, 5]) == (0.15, 0.15, 0.15)


def test_map_image_unobserved_view_colours_hand_picked_cells():
    image = map_image(UNOBSERVED, VALID, view="unobserved")
    assert tuple(image[100, 100]) == (0.55, 0.75, 0.95)          # U (floor, unseen)
    assert tuple(image[30, 20]) == (0.55, 0.75, 0.95)            # U (non-floor, unseen)
    assert tuple(image[192, 128]) == (0.15, 0.15, 0.15)          # observed: dark
    assert tuple(image[5, 5]) == (0.55, 0.55, 0.55)              # outside V


def test_map_image_rejects_mismatched_valid():
    with pytest.raises(ValueError):
        map_image(FLOOR, VALID[:10])
    with pytest.raises(ValueError):
        map_image(FLOOR, view="probability")


def test_variance_map_hand_worked():
    samples = np.zeros((4, SIZE, SIZE), dtype=bool)
    samples[:2, 100, 100] = True        # p = 1/2 -> 1/4
    samples[:1, 101, 100] = True        # p = 1/4 -> 3/16
    samples[:, 102, 100] = True         # p = 1 -> 0
    samples[:2, 5, 5] = True            # outside V: shown as 0
    samples[:2, 192, 128] = True        # observed (not in U): shown as 0
    variance = variance_map(samples, UNOBSERVED, VALID)
    assert variance[100, 100] == 0.25
    assert variance[101, 100] == 3 / 16
    assert variance[102, 100] == 0.0
    assert variance[5, 5] == 0.0 and variance[192, 128] == 0.0
    assert np.count_nonzero(variance) == 2


# --- method colours ---------------------------------------------------------------------------


def test_method_colours_same_base_name_same_colour():
    labels = ["fm_xattn (ema_fm_xattn) [steps 25, s 2]", "fm_xattn (fm_xattn)",
              "fm_xattn[steps 50]", "unet (unet)", "unet"]
    colours = method_colours(labels)
    assert set(colours) == set(labels)
    assert len({colours[label] for label in labels[:3]}) == 1
    assert colours["unet (unet)"] == colours["unet"]
    assert colours["unet"] != colours["fm_xattn (fm_xattn)"]
    assert all(c.startswith("#") and len(c) == 7 for c in colours.values())


def test_method_colours_stable_across_calls_and_orders():
    first = method_colours(["unet (unet)", "lama (lama)"])
    second = method_colours(["my_new_method", "diffusion (ema)", "unet (best)", "all_floor"])
    assert first["unet (unet)"] == second["unet (best)"]
    # an unknown name does not take a registered method's colour
    registered = set(method_colours(list(figures.REGISTERED_METHODS)).values())
    assert second["my_new_method"] not in registered


def test_method_colours_registered_names_are_distinct_and_follow_the_registry():
    names = list(method_classes())
    assert names[:len(figures.REGISTERED_METHODS)] == list(figures.REGISTERED_METHODS)
    colours = method_colours(names)
    assert len(set(colours.values())) == len(names)


def test_method_colours_unknown_names_by_first_appearance():
    a = method_colours(["zeta", "alpha"])
    b = method_colours(["alpha", "zeta"])
    assert a["zeta"] == b["alpha"] and a["alpha"] == b["zeta"]
    assert a["zeta"] != a["alpha"]


# --- binning and counting ---------------------------------------------------------------------


def test_binned_mean_hand_worked():
    edges = [0.1, 0.2, 0.4, 0.6, 1.0]          # bins [.1,.2) [.2,.4) [.4,.6) [.6,1.0]
    x = [0.05, 0.15, 0.2, 0.39, 0.7, 1.0, 1.5, 0.3, NAN]
    y = [1.0, 3.0, 2.0, 4.0, 5.0, 7.0, 9.0, NAN, 100.0]
    centres, means, counts = binned_mean(x, y, edges)
    np.testing.assert_allclose(centres, [0.15, 0.3, 0.5, 0.8])
    # bin 0: 0.05 (below the first edge) and 0.15 -> (1 + 3) / 2
    # bin 1: 0.2 (on an edge goes right) and 0.39 -> 3; 0.3 has y = NaN: ignored
    # bin 2: empty; bin 3: 0.7, 1.0 (the last edge) and 1.5 (beyond) -> 7
    np.testing.assert_array_equal(counts, [2, 2, 0, 3])
    assert counts.dtype == np.int64
    np.testing.assert_allclose(means[[0, 1, 3]], [2.0, 3.0, 7.0])
    assert math.isnan(means[2])


def test_binned_mean_all_nan_and_bad_edges():
    _centres, means, counts = binned_mean([NAN, 0.3], [0.5, NAN], [0.0, 0.5, 1.0])
    assert np.isnan(means).all() and counts.tolist() == [0, 0]
    with pytest.raises(ValueError):
        binned_mean([0.1], [0.1], [0.5, 0.5])
    with pytest.raises(ValueError):
        binned_mean([0.1, 0.2], [0.1], [0.0, 1.0])


def test_tier_counts_hand_made_records():
    records = [
        {"tier": "easy", "ood": 0}, {"tier": "easy", "ood": 0}, {"tier": "easy", "ood": 1},
        {"tier": "learnable", "ood": 1}, {"tier": "below_release", "ood": 0},
        {"tier": "negligible", "ood": "1"}, {"tier": "learnable", "ood": "0"},
    ]
    assert tier_counts(records) == {
        ("easy", "ID"): 2, ("easy", "OOD"): 1,
        ("learnable", "ID"): 1, ("learnable", "OOD"): 1,
        ("other", "ID"): 1, ("other", "OOD"): 1,
    }
    assert set(tier_counts([]).values()) == {0}


# --- the camera marker ------------------------------------------------------------------------


def test_camera_marker_sits_at_the_camera_cell_centre():
    figure = Figure()
    FigureCanvasAgg(figure)
    ax = figure.subplots()
    figures._draw_camera(ax)
    figures._draw_camera(ax, (64, 64))  # a 4x pooled map: the same point, in its pixels
    (line, pooled) = ax.lines
    np.testing.assert_allclose(line.get_xydata(), [[128.0, 192.0]])
    np.testing.assert_allclose(pooled.get_xydata(), [[(128.5 / 4) - 0.5, (192.5 / 4) - 0.5]])
    assert line.get_marker() == "^" and line.get_markerfacecolor() == "#ffd700"


# --- figures ----------------------------------------------------------------------------------


def gallery_row(obs_id: str, methods: list[str]) -> GalleryRow:
    outputs = {label: FLOOR | rect((40, 60), (40, 60 + 10 * i)) for i, label in
               enumerate(methods)}
    return GalleryRow(obs_id=obs_id, observed_floor=OBSERVED_FLOOR, unobserved=UNOBSERVED,
                      floor=FLOOR, valid=VALID, outputs=outputs)


def test_qualitative_grid_has_a_camera_marker_on_every_map_panel(tmp_path):
    one = opened(qualitative_grid(tmp_path / "one.png", [gallery_row("obs_1", ["unet (unet)"])],
                                  ["unet (unet)"], dpi=DPI))
    labels = ["unet (unet)", "lama (lama)", "fm_xattn (ema) [steps 25, s 2]"]
    three = opened(qualitative_grid(tmp_path / "three.png", [gallery_row("obs_1", labels)],
                                    labels, dpi=DPI))
    assert one.width >= 4 * 1.6 * DPI and one.height >= 1.6 * DPI
    assert three.width > one.width
    assert camera_yellow(three).sum() > camera_yellow(one).sum() > 0
    assert yellow_blobs(one) == 4      # F_obs, U, F*, one method
    assert yellow_blobs(three) == 6


def test_qualitative_grid_missing_method_is_a_blank_panel(tmp_path):
    rows = [gallery_row("obs_1", ["unet (unet)", "lama (lama)"]),
            gallery_row("obs_2", ["unet (unet)"])]
    path = qualitative_grid(tmp_path / "grid.png", rows, ["unet (unet)", "lama (lama)"],
                            dpi=DPI)
    image = opened(path)
    assert yellow_blobs(image) == 5 + 4     # obs_2 has no lama panel: no map, no camera
    assert image.height >= 2 * 1.6 * DPI


def test_sample_strip_writes_a_png(tmp_path):
    samples = np.stack([FLOOR, FLOOR | rect((40, 60), (40, 120)), FLOOR & ~rect((60, 90),
                                                                                (40, 80))])
    rows = [("obs_1", samples, UNOBSERVED, VALID), ("obs_2", samples[:2], UNOBSERVED, VALID)]
    image = opened(sample_strip(tmp_path / "strip.png", "diffusion (ema) [steps 25]", rows,
                                dpi=DPI))
    assert image.width >= 4 * 1.6 * DPI and image.height >= 2 * 1.6 * DPI
    assert yellow_blobs(image) == 3 + 1 + 2 + 1   # samples and variance panels


def test_reliability_curve_with_a_nan_only_method(tmp_path):
    rng = np.random.default_rng(0)
    good = [{"r_cond": float(r), "umr_best": float(0.3 - 0.2 * r)}
            for r in rng.uniform(0.05, 1.0, 40)]
    nan_only = [{"r_cond": 0.3, "umr_best": NAN}, {"r_cond": None, "umr_best": None}]
    image = opened(reliability_curve(tmp_path / "rel.png",
                                     {"unet (unet)": good, "lama (lama)": nan_only}, dpi=DPI))
    assert image.width > 300 and image.height > 200


def test_data_histograms_writes_a_png(tmp_path):
    records = [{"ood": i % 3 == 0, "floor_prevalence": (i % 10) / 10,
                "difficulty": (1 - r) / r} for i, r in enumerate(np.linspace(0.1, 1.0, 30))]
    records.append({"ood": 0, "floor_prevalence": None, "difficulty": math.inf})
    image = opened(data_histograms(tmp_path / "hist.png", records, dpi=DPI))
    assert image.width > 400
    # one group empty still draws, its colour then only in the legends
    id_only = opened(data_histograms(tmp_path / "id_only.png",
                                     [r for r in records if not r["ood"]], dpi=DPI))
    ood = figures.GROUP_COLOURS["OOD"]
    assert colour_pixels(image, ood) > 5 * colour_pixels(id_only, ood)
    assert colour_pixels(id_only, figures.GROUP_COLOURS["ID"]) > 200  # the ID bars


def test_tier_proportions_writes_a_png(tmp_path):
    records = [{"tier": t, "ood": o} for t, o in
               [("easy", 0), ("easy", 1), ("learnable", 0), ("below_release", 0)]]
    bars = opened(tier_proportions(tmp_path / "tiers.png", records, dpi=DPI))
    empty = opened(tier_proportions(tmp_path / "none.png", [], dpi=DPI))
    for group in ("ID", "OOD"):  # bars of both groups; the empty figure has the legend only
        colour = figures.GROUP_COLOURS[group]
        assert colour_pixels(bars, colour) > 5 * colour_pixels(empty, colour)


def summary(method: str, samples: int, ood: bool = True) -> dict:
    curve = [[0.5 + 0.05 * k, 0.1] for k in range(samples)]
    return {"method": method, "samples": samples,
            "boundary": {"var_interior": [1e-4 * samples, 1e-5],
                         "var_boundary": [2e-2 if samples > 1 else 0.0, 1e-3]},
            "k_sensitivity": {"ID": curve,
                              "OOD": curve if ood else [[None, None]] * samples}}


def test_boundary_variance_writes_a_png(tmp_path):
    summaries = [summary("unet (unet)", 1), summary("diffusion (ema)", 4),
                 summary("fm_xattn (ema) [s 2]", 8)]
    image = opened(boundary_variance(tmp_path / "boundary.png", summaries, dpi=DPI))
    colours = method_colours(["unet", "diffusion", "fm_xattn"])
    assert colour_pixels(image, colours["diffusion"]) > 50  # its bars
    assert colour_pixels(image, colours["fm_xattn"]) > 50
    assert colour_pixels(image, colours["unet"]) == 0  # K = 1: no variance, no bar


def test_boundary_variance_with_only_deterministic_methods(tmp_path):
    image = opened(boundary_variance(tmp_path / "boundary.png",
                                     [summary("unet (unet)", 1), summary("lama (lama)", 1)],
                                     dpi=DPI))
    colours = method_colours(["unet", "lama"])
    assert colour_pixels(image, colours["unet"]) == colour_pixels(image, colours["lama"]) == 0


def test_probability_calibration_draws_each_method_with_a_block(tmp_path):
    from flatlands.evaluation import calibration

    probability = np.array([[[0.05, 0.5], [0.97, 1.0]]])
    floor = np.array([[[False, True], [True, True]]])
    bins = calibration.histogram(probability, floor, np.ones_like(floor))
    record = {"pbin": {key: bins[key][0].tolist() for key in calibration.HISTOGRAM_KEYS}}
    block = calibration.summary([record])
    summaries = [{"method": "unet", "samples": 1, "probability": block},
                 {"method": "diffusion", "samples": 4, "probability": block},
                 {"method": "lama", "samples": 1}]  # no histograms: left out
    image = opened(probability_calibration(tmp_path / "p.png", summaries, dpi=DPI))
    colours = method_colours(["unet", "diffusion", "lama"])
    assert colour_pixels(image, colours["unet"]) > 20
    assert colour_pixels(image, colours["diffusion"]) > 20
    assert colour_pixels(image, colours["lama"]) == 0
    empty = opened(probability_calibration(tmp_path / "e.png", summaries[2:], dpi=DPI))
    assert colour_pixels(empty, colours["lama"]) == 0


def test_k_sensitivity_with_and_without_ood(tmp_path):
    both = opened(k_sensitivity(tmp_path / "k.png", [summary("unet (unet)", 1),
                                                      summary("diffusion (ema)", 4)], dpi=DPI))
    id_only = opened(k_sensitivity(tmp_path / "k_id.png",
                                   [summary("unet (unet)", 1, ood=False),
                                    summary("diffusion (ema)", 4, ood=False)], dpi=DPI))
    assert both.width > id_only.width      # the OOD panel is drawn only when finite


def test_guidance_curve_writes_a_png(tmp_path):
    rows = [{"value": s, "stochastic": {"ID": {"iou_best": [0.6 + 0.01 * s, 0.1],
                                               "mes": [0.3, 0.05], "var": [0.02 / s, 0.01]},
                                        "OOD": {"iou_best": [None, None], "mes": [None, None],
                                                "var": [None, None]}}}
            for s in (3, 0.5, 1, 2)]
    id_only = opened(guidance_curve(tmp_path / "guidance.png", rows, dpi=DPI))
    # the OOD values are all missing: no OOD line (nor legend entry), the ID lines drawn
    assert colour_pixels(id_only, figures.GROUP_COLOURS["OOD"]) == 0
    assert colour_pixels(id_only, figures.GROUP_COLOURS["ID"]) > 100
    with_ood = [{**row, "stochastic": {**row["stochastic"],
                                       "OOD": row["stochastic"]["ID"]}} for row in rows]
    both = opened(guidance_curve(tmp_path / "steps.png", with_ood, parameter="steps",
                                 label="diffusion", dpi=DPI))
    assert colour_pixels(both, figures.GROUP_COLOURS["OOD"]) > 100
    with pytest.raises(ValueError):
        guidance_curve(tmp_path / "x.png", rows, parameter="temperature", dpi=DPI)


def test_multi_solution_panel_has_a_camera_on_every_map(tmp_path):
    solutions = np.stack([FLOOR, FLOOR | rect((40, 60), (40, 210))])
    samples = {"diffusion (ema)": np.stack([FLOOR, FLOOR, solutions[1]]),
               "lama_ensemble": solutions[:1]}
    image = opened(multi_solution_panel(tmp_path / "multi.png", OBSERVED_FLOOR, UNOBSERVED,
                                        VALID, solutions, samples, dpi=DPI))
    # row 0: F_obs + 2 solutions + Var; row 1: 3 samples + Var; row 2: 1 sample + Var
    assert yellow_blobs(image) == 4 + 4 + 2
    assert image.height >= 3 * 1.6 * DPI
