"""Tests for the synthetic multi-solution study (flatlands.evaluation.multi_solution) and
``flatlands multisolution``, on hand-worked rectangle observations.

The hand-worked case (``room_case``), rows x cols half-open:

- V: A rows 0:200 (all cols), B cols 0:200 (all rows), C everything -> V^syn = rows 0:200 x
  cols 0:200 = 40000 cells (rows 200:256 are valid in B and C only: outside V^syn).
- observed O: A rows 100:200 x cols 50:150, B rows 100:200 x cols 60:150, C rows 100:200 x
  cols 50:160 -> observed by all: rows 100:200 x cols 60:150 = 9000 cells.
- F*: A rows 20:200 x cols 20:140, B rows 20:200 x cols 20:130, C rows 30:200 x cols 20:140.
  On the cells observed by all: floor in all on cols 60:130 (7000 = |F_obs^syn|), floor in
  A and C but not B on cols 130:140 (1000 = |Delta_d|), non-floor in all on cols 140:150
  (1000, stays observed).
- U^syn = V^syn minus the 9000 cells observed by all, plus Delta_d: 31000 + 1000 = 32000.
- On M_eval: |G_A| = 21600 - 7000 = 14600, |G_B| = 19800 - 7000 = 12800,
  |G_C| = 20400 - 7000 = 13400; |G_A & G_B| = 12800, |G_A & G_C| = 13400,
  |G_B & G_C| = 18700 - 7000 = 11700.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from flatlands import cli
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation import multi_solution as ms
from flatlands.io.release import write_release
from flatlands.methods import create_method, observation_seed
from flatlands.observation import Observation
from flatlands.workflows.multi_solution import run_study

SIZE = 256


def rect(rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
    mask = np.zeros((SIZE, SIZE), dtype=bool)
    mask[rows[0]:rows[1], cols[0]:cols[1]] = True
    return mask


def make(obs_id, valid, floor, observed, scene=None, split="test") -> Observation:
    """An observation made as SPEC §2 says: F* &= V, O &= V, F_obs = F* & O, U = V & ~O."""
    floor, observed = floor & valid, observed & valid
    metadata = {} if scene is None else {"scene": {"dataset": "Procedural", "scene_id": scene}}
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & observed,
                       unobserved=valid & ~observed, metadata=metadata, split=split,
                       source="Procedural")


def room_inputs() -> list[Observation]:
    everything = np.ones((SIZE, SIZE), dtype=bool)
    return [
        make("A", rect((0, 200), (0, 256)), rect((20, 200), (20, 140)),
             rect((100, 200), (50, 150))),
        make("B", rect((0, 256), (0, 200)), rect((20, 200), (20, 130)),
             rect((100, 200), (60, 150))),
        make("C", everything, rect((30, 200), (20, 140)), rect((100, 200), (50, 160))),
    ]


@pytest.fixture(scope="module")
def room_case() -> ms.MultiSolutionCase:
    return ms.build_case(room_inputs(), "room")


# --------------------------------------------------------------------------- construction


def test_hand_worked_counts(room_case):
    assert room_case.obs_ids == ("A", "B", "C")
    assert room_case.sizes() == {"n_observed": 7000, "n_valid": 40000, "n_eval": 32000,
                                 "n_disagreement": 1000}
    assert np.array_equal(room_case.valid, rect((0, 200), (0, 200)))
    assert np.array_equal(room_case.observed_floor, rect((100, 200), (60, 130)))
    assert np.array_equal(room_case.disagreement, rect((100, 200), (130, 140)))
    assert np.count_nonzero(room_case.unobserved) == 32000
    assert np.array_equal(room_case.eval_mask, room_case.unobserved)  # U^syn <= V^syn
    expected = np.stack([rect((20, 200), (20, 140)), rect((20, 200), (20, 130)),
                         rect((30, 200), (20, 140))])
    assert np.array_equal(room_case.solutions, expected)


def test_conflicting_cell_is_promoted_and_agreeing_non_floor_stays_observed(room_case):
    # (150, 135): observed by all three, floor in A and C, non-floor in B
    assert room_case.disagreement[150, 135] and room_case.unobserved[150, 135]
    assert not room_case.observed_floor[150, 135]
    # (150, 145): observed by all three as non-floor: observed, not floor, not in Delta_d
    assert not room_case.unobserved[150, 145] and not room_case.observed_floor[150, 145]
    assert not room_case.disagreement[150, 145]
    # (150, 55): observed floor in A and C, unobserved in B: unobserved, not Delta_d
    assert room_case.unobserved[150, 55] and not room_case.disagreement[150, 55]
    # (220, 100): valid in B and C only: outside V^syn, so neither observed nor unobserved
    assert not room_case.valid[220, 100] and not room_case.unobserved[220, 100]


def test_solutions_agree_with_the_evidence_and_invariants_hold(room_case):
    observed = room_case.valid & ~room_case.unobserved
    for j, solution in enumerate(room_case.solutions):
        assert np.array_equal(solution & observed, room_case.observed_floor)
        ms.as_observation(room_case, j).check()
    observation = ms.as_observation(room_case, 1)
    assert observation.obs_id == "room" and np.array_equal(observation.floor,
                                                           room_case.solutions[1])


def test_pairwise_iou_by_hand(room_case):
    expected = np.array([[1.0, 12800 / 14600, 13400 / 14600],
                         [12800 / 14600, 1.0, 11700 / 14500],
                         [13400 / 14600, 11700 / 14500, 1.0]])
    np.testing.assert_allclose(room_case.pairwise_iou(), expected, rtol=0, atol=1e-12)


def test_empty_observed_floor_raises_naming_the_case():
    inputs = room_inputs()
    # D sees the same footprint but its floor is elsewhere: AND_i F_obs^(i) is empty
    everything = np.ones((SIZE, SIZE), dtype=bool)
    inputs.append(make("D", everything, rect((0, 50), (0, 256)), rect((100, 200), (50, 150))))
    with pytest.raises(FlatLandsDataError, match="F_obs") as info:
        ms.build_case(inputs, "case_empty")
    assert info.value.where == "case_empty"


def test_bad_inputs_are_refused():
    inputs = room_inputs()
    with pytest.raises(FlatLandsDataError, match="at least 2"):
        ms.build_case(inputs[:1], "one")
    small = Observation(obs_id="S", floor=np.zeros((64, 64), bool), valid=np.ones((64, 64), bool),
                        observed_floor=np.zeros((64, 64), bool),
                        unobserved=np.ones((64, 64), bool))
    with pytest.raises(FlatLandsDataError, match=r"A .* and S .* not on one grid"):
        ms.build_case([inputs[0], small], "grid")
    # inputs whose F_obs is not F* & O: a seen floor cell left out of every F_obs looks
    # like agreeing non-floor, and the solution check catches it
    lying = []
    for obs in inputs:
        hidden_floor = obs.observed_floor.copy()
        hidden_floor[150, 70] = False
        lying.append(Observation(obs_id=obs.obs_id, floor=obs.floor, valid=obs.valid,
                                 observed_floor=hidden_floor, unobserved=obs.unobserved))
    with pytest.raises(FlatLandsDataError, match="disagrees with the shared evidence") as info:
        ms.build_case(lying, "lying")
    assert info.value.where == "lying (solution A)"
    # one lying input only: the cell becomes a disagreement instead, and the case is fine
    case = ms.build_case([*inputs[:2], lying[2]], "one_lie")
    assert case.disagreement[150, 70] and case.unobserved[150, 70]


# --------------------------------------------------------------------------- select_groups


def scene_inputs() -> list[Observation]:
    """Scene s1: four rooms, x1..x3 with the right wall at cols 140, 138, 136 and x4 a small
    outlier; scene s0: two rooms only; scene s2: three identical rooms."""
    everything = np.ones((SIZE, SIZE), dtype=bool)
    seen = rect((100, 200), (50, 150))

    def room(obs_id, scene, rows, cols):
        return make(obs_id, everything, rect(rows, cols), seen, scene=scene)

    return [
        room("x4", "s1", (150, 200), (20, 60)),
        room("x2", "s1", (20, 200), (20, 138)),
        room("y1", "s0", (20, 200), (20, 140)),
        room("x1", "s1", (20, 200), (20, 140)),
        room("z1", "s2", (20, 200), (20, 140)),
        room("x3", "s1", (20, 200), (20, 136)),
        room("y2", "s0", (20, 200), (20, 139)),
        room("z2", "s2", (20, 200), (20, 140)),
        room("z3", "s2", (20, 200), (20, 140)),
        make("n1", everything, rect((20, 200), (20, 140)), seen),  # no scene id: left out
    ]


def test_floor_iou_matrix_by_hand():
    by_id = {obs.obs_id: obs for obs in scene_inputs()}
    iou = ms.floor_iou_matrix([by_id["x1"], by_id["x2"], by_id["x4"]])
    expected = np.array([[1.0, 118 / 120, 2000 / 21600],
                         [118 / 120, 1.0, 2000 / 21240],
                         [2000 / 21600, 2000 / 21240, 1.0]])
    np.testing.assert_allclose(iou, expected, rtol=0, atol=1e-12)


def test_select_groups_picks_the_most_similar_observations_of_one_scene():
    inputs = scene_inputs()
    # s0 has only 2 observations, s2's solutions are all identical: only s1 qualifies
    assert ms.select_groups(inputs, size=3, groups=3) == [("x1", "x2", "x3")]
    assert ms.select_groups(inputs, size=3, groups=3, min_eval=70000) == []
    # with size 2, s0 qualifies and comes first (sorted scene ids)
    assert ms.select_groups(inputs, size=2, groups=2) == [("y1", "y2"), ("x1", "x2")]


# --------------------------------------------------------------------------- run_study


def methods():
    return [(name, create_method(name)) for name in ("all_obstacle", "all_floor")]


def test_run_study_scores_by_hand_and_resumes(room_case, tmp_path):
    out = tmp_path / "study"
    summary = run_study([room_case], methods(), out, samples=3, seed=5, progress=False)
    rows = {row["method"]: row for row in summary["rows"]}
    # all_obstacle: no floor on M_eval, every solution has floor there -> all distances 1
    assert rows["all_obstacle"] == {"case": "room", "method": "all_obstacle", "K": 1,
                                    "d_pg": 1.0, "d_gp": 1.0, "d_sym": 1.0, "coverage": 0.0,
                                    "diversity": 0.0}
    # all_floor: Y & M_eval = M_eval, so d(Y, G_j) = 1 - |G_j & M_eval| / |M_eval|
    distances = np.array([17400, 19200, 18600]) / 32000
    assert rows["all_floor"]["K"] == 1
    assert rows["all_floor"]["d_pg"] == pytest.approx(distances.min(), abs=1e-12)
    assert rows["all_floor"]["d_gp"] == pytest.approx(distances.mean(), abs=1e-12)
    assert rows["all_floor"]["d_sym"] == pytest.approx(
        (distances.min() + distances.mean()) / 2, abs=1e-12)
    assert rows["all_floor"]["coverage"] == 0.0
    assert summary["cases"] == [{"name": "room", "obs_ids": ["A", "B", "C"],
                                 "n_observed": 7000, "n_valid": 40000, "n_eval": 32000,
                                 "n_disagreement": 1000,
                                 "pairwise_iou_min": pytest.approx(11700 / 14500),
                                 "pairwise_iou_max": pytest.approx(13400 / 14600)}]
    assert summary["methods"][1]["method"] == "all_floor"
    assert summary["methods"][1]["d_pg"] == [pytest.approx(distances.min()), 0.0]

    # files: the case, the samples, the tables
    case = ms.load_case(out, "room")
    assert case.obs_ids == ("A", "B", "C")
    assert np.array_equal(case.unobserved, room_case.unobserved)
    assert np.array_equal(case.solutions, room_case.solutions)
    floor_samples = ms.load_samples(out, "all_floor", "room")
    assert floor_samples.shape == (1, SIZE, SIZE)
    assert np.array_equal(floor_samples[0], room_case.observed_floor | room_case.unobserved)
    assert ms.load_study(out) == summary
    csv_lines = (out / ms.CSV_FILE).read_text().splitlines()
    assert csv_lines[0] == "case,method,K,d_pg,d_gp,d_sym,coverage,diversity"
    assert csv_lines[1] == "room,all_obstacle,1,1.0,1.0,1.0,0.0,0.0"
    table = (out / ms.MARKDOWN_FILE).read_text()
    assert "| Method | K | d_p→g | d_g→p | d_sym ↓ | Cov. ↑ | Div. ↑ |" in table
    assert "| all_obstacle | 1 | 1.000 | 1.000 | 1.000 | 0.00 | – |" in table
    assert "|F_obs| = 7000, |V| = 40000, |M_eval| = 32000, |Δ_d| = 1000" in table
    assert ms.render_study(summary) == table

    # a rerun reads the samples back instead of rewriting them
    sample_file = ms.samples_path(out, "all_floor", "room")
    before = os.stat(sample_file).st_mtime_ns
    os.utime(sample_file, ns=(before - 10**9, before - 10**9))
    again = run_study([room_case], methods(), out, samples=3, seed=5, progress=False)
    assert os.stat(sample_file).st_mtime_ns == before - 10**9
    assert again["rows"] == summary["rows"]
    # ... and refuses another case under the same name
    other = ms.build_case(room_inputs()[:2], "room")
    with pytest.raises(FlatLandsDataError, match="different case"):
        run_study([other], methods(), out, progress=False)


def test_stochastic_method_draws_k_seeded_samples(room_case, tmp_path):
    method = create_method("uniform_random")
    summary = run_study([room_case], [("uniform_random", method)], tmp_path, samples=2,
                           seed=3, progress=False)
    row = summary["rows"][0]
    assert row["K"] == 2 and summary["methods"][0]["samples"] == 2
    drawn = ms.load_samples(tmp_path, "uniform_random", "room")
    expected = method.complete(room_case.observed_floor[None], room_case.unobserved[None], 2,
                               [observation_seed(3, "room")])[0]
    assert np.array_equal(drawn, expected)
    mask = room_case.eval_mask
    between = np.count_nonzero((drawn[0] ^ drawn[1]) & mask) / np.count_nonzero(
        (drawn[0] | drawn[1]) & mask)
    assert row["diversity"] == pytest.approx(between, abs=1e-12)
    # a rerun with another K refuses the samples written with K = 2
    with pytest.raises(FlatLandsDataError, match="another run"):
        run_study([room_case], [("uniform_random", method)], tmp_path, samples=3, seed=3,
                     progress=False)


def test_safe_label():
    assert ms.safe_label("unet (run1)") == "unet_run1"
    assert ms.safe_label("fm_xattn s=2.0") == "fm_xattn_s_2.0"


# --------------------------------------------------------------------------- the command


@pytest.fixture(autouse=False)
def all_subcommands():
    # cli.main imports every command module; skip while one of them is still unwritten
    for name in cli.SUBCOMMANDS:
        if importlib.util.find_spec(f"flatlands.commands.{name}") is None:
            pytest.importorskip(f"flatlands.commands.{name}")


@pytest.fixture(scope="module")
def scene_release(tmp_path_factory):
    root = tmp_path_factory.mktemp("multi") / "release"
    write_release(scene_inputs(), root)
    return root


def test_command_end_to_end(all_subcommands, scene_release, tmp_path, capsys):
    out = tmp_path / "auto"
    status = cli.main(["multisolution", "--data", str(scene_release), "--size", "3",
                       "--groups", "2", "--methods", "all_floor", "all_obstacle",
                       "-K", "2", "--out", str(out), "--quiet"])
    assert status == 0
    printed = capsys.readouterr().out
    assert "only 1 of 2 groups found" in printed
    assert "| all_floor | 1 |" in printed and f"wrote {out}/multi_solution.md" in printed
    summary = ms.load_study(out)
    assert [case["obs_ids"] for case in summary["cases"]] == [["x1", "x2", "x3"]]
    assert (out / "cases" / "case_000.npz").is_file()
    assert (out / "samples" / "all_obstacle" / "case_000.npz").is_file()

    out = tmp_path / "explicit"
    status = cli.main(["multisolution", "--data", str(scene_release), "--group", "A1", "x2",
                       "--methods", "all_floor", "--out", str(out), "--quiet"])
    assert status == 2
    error = capsys.readouterr().err
    assert str(scene_release) in error and "A1" in error
    assert error.startswith("flatlands multisolution: error: --group A1 x2: no observation A1")
    # a release folder's name given as the id: the hint says to drop the prefix
    status = cli.main(["multisolution", "--data", str(scene_release), "--group", "obs_x1", "x2",
                       "--methods", "all_floor", "--out", str(out), "--quiet"])
    assert status == 2
    assert ("ids are folder names without 'obs_', e.g. x1"
            in capsys.readouterr().err)
    status = cli.main(["multisolution", "--data", str(scene_release), "--group", "x1", "x4",
                       "--group", "y1", "y2", "--methods", "all_floor", "--out", str(out),
                       "--quiet"])
    assert status == 0
    summary = ms.load_study(out)
    assert [case["obs_ids"] for case in summary["cases"]] == [["x1", "x4"], ["y1", "y2"]]
    assert [row["case"] for row in summary["rows"]] == ["case_000", "case_001"]


# --------------------------------------------------------------------------- across scenes


def similar_rooms() -> list[Observation]:
    """Six rooms of five scenes, all seen through O = rows 100:200 x cols 48:148
    (10000 cells, everything valid); edges on multiples of 4, so 4 x 4 pooling is exact.

    F_obs (= floor & O), rows x cols:

    - d1 (sd): 152:200 x 48:60 (576), a small outlier;
    - a1 (sa): 100:200 x 48:140 (9200);
    - a2 (sa): a1 less the block 152:160 x 100:108 (9136): IoU(a1, a2) = 9136/9200 =
      0.993, the most similar pair overall, but of one scene;
    - e1 (se): no observed floor (floor rows 0:80 only): overlaps no one;
    - b1 (sb): 100:196 x 48:140 (8832): IoU(a1, b1) = 8832/9200 = 0.960;
    - c1 (sc): 100:200 x 48:136 (8800): IoU(a1, c1) = 8800/9200 = 0.957, IoU(b1, c1) =
      8448/9184 = 0.920, IoU(a2, b1) = 8768/9200 = 0.953.

    Case (a1, b1, c1): all floor on 100:196 x 48:136 (8448 = |F_obs^syn|), all non-floor on
    cols 140:148 (800), Delta_d the other 752 cells of O; |U^syn| = 65536 - 10000 + 752 =
    56288, |U^syn| / |V^syn| = 0.8589.
    """
    everything = np.ones((SIZE, SIZE), dtype=bool)
    seen = rect((100, 200), (48, 148))

    def room(obs_id, scene, floor):
        return make(obs_id, everything, floor, seen, scene=scene)

    a2_floor = rect((20, 200), (20, 140)) & ~rect((152, 160), (100, 108))
    return [
        room("d1", "sd", rect((152, 200), (20, 60))),
        room("a1", "sa", rect((20, 200), (20, 140))),
        room("a2", "sa", a2_floor),
        room("e1", "se", rect((0, 80), (0, 256))),
        room("b1", "sb", rect((20, 196), (20, 140))),
        room("c1", "sc", rect((20, 200), (20, 136))),
    ]


def test_observed_floor_scores_by_hand():
    inputs = similar_rooms()
    keys = [ms.scene_key(obs) for obs in inputs]
    scores = ms.observed_floor_scores(np.stack([obs.observed_floor for obs in inputs]), keys)
    exact = ms.observed_floor_scores(np.stack([obs.observed_floor for obs in inputs]), keys,
                                     factor=1)
    np.testing.assert_allclose(scores, exact, rtol=1e-6)
    d1, a1, a2, e1, b1, c1 = range(6)
    assert scores.dtype == np.float32
    assert scores[a1, b1] == pytest.approx(8832 / 9200, rel=1e-6)
    assert scores[b1, c1] == pytest.approx(8448 / 9184, rel=1e-6)
    assert scores[a2, b1] == pytest.approx(8768 / 9200, rel=1e-6)
    assert scores[a1, d1] == pytest.approx(576 / 9200, rel=1e-6)
    assert scores[a1, a2] == -np.inf  # one scene (its IoU, 0.993, would be the best)
    assert (scores[e1] == -np.inf).all()  # no observed floor: overlaps no one
    assert (np.diag(scores) == -np.inf).all()
    np.testing.assert_array_equal(scores, scores.T)


def test_across_scenes_picks_the_similar_rooms_of_distinct_scenes():
    inputs = similar_rooms()
    assert ms.select_groups(inputs, size=3, scope="all") == [("a1", "b1", "c1")]
    # the fourth goes to the poor outlier d1, not to a2 of scene sa
    assert ms.select_groups(inputs, size=4, scope="all") == [("a1", "b1", "c1", "d1")]
    # after (a1, b1), a2 leaves with its scene sa: the next pair is (d1, c1), not (a2, c1)
    assert ms.select_groups(inputs, size=2, groups=3, scope="all") == [("a1", "b1"),
                                                                       ("d1", "c1")]
    # pool: the first 5 only (c1 out), so the third is d1 again
    assert ms.select_groups(inputs, size=3, scope="all", pool=5) == [("a1", "b1", "d1")]
    # scope="scene" sees sa's two views only
    assert ms.select_groups(inputs, size=3) == []
    with pytest.raises(ValueError, match="scope"):
        ms.select_groups(inputs, scope="rooms")


def test_max_unobserved_rejects_a_mostly_unobserved_group():
    inputs = similar_rooms()
    by_id = {obs.obs_id: obs for obs in inputs}
    case = ms.build_case([by_id[i] for i in ("a1", "b1", "c1")], "abc")
    assert case.sizes() == {"n_observed": 8448, "n_valid": 65536, "n_eval": 56288,
                            "n_disagreement": 752}
    assert ms.unobserved_fraction(case) == pytest.approx(56288 / 65536, abs=1e-12)
    assert ms.select_groups(inputs, size=3, scope="all", max_unobserved=0.86) == [
        ("a1", "b1", "c1")]
    # every 3-group here has U^syn / V^syn >= 0.8589: all are refused
    assert ms.select_groups(inputs, size=3, scope="all", max_unobserved=0.85) == []
    # the scene scope applies it too: s1's (x1, x2, x3) has U^syn = V^syn minus its
    # 10000 seen cells plus Delta_d (rows 100:200, cols 136:140): 56336 / 65536 = 0.860
    assert ms.select_groups(scene_inputs(), size=3, max_unobserved=0.86) == [
        ("x1", "x2", "x3")]
    assert ms.select_groups(scene_inputs(), size=3, max_unobserved=0.85) == []


@pytest.fixture(scope="module")
def rooms_release(tmp_path_factory):
    root = tmp_path_factory.mktemp("rooms") / "release"
    write_release(similar_rooms(), root)
    return root


def test_command_across_scenes(all_subcommands, rooms_release, tmp_path, capsys):
    out = tmp_path / "across"
    status = cli.main(["multisolution", "--data", str(rooms_release), "--across-scenes",
                       "--size", "3", "--max-unobserved", "0.9", "--methods", "all_floor",
                       "--out", str(out), "--quiet"])
    assert status == 0
    printed = capsys.readouterr().out
    assert "|F_obs| = 8448, |V| = 65536, |M_eval| = 56288, |Δ_d| = 752" in printed
    summary = ms.load_study(out)
    assert [case["obs_ids"] for case in summary["cases"]] == [["a1", "b1", "c1"]]
    # the --across-scenes default limit, 0.75, refuses every group: exit status 2
    status = cli.main(["multisolution", "--data", str(rooms_release), "--across-scenes",
                       "--size", "3", "--methods", "all_floor", "--out",
                       str(tmp_path / "refused"), "--quiet"])
    assert status == 2
    assert "distinct scenes" in capsys.readouterr().err
    # the release lists a1, a2, b1, c1, d1, e1: --pool 3 leaves two scenes only
    status = cli.main(["multisolution", "--data", str(rooms_release), "--across-scenes",
                       "--size", "3", "--max-unobserved", "1", "--pool", "3", "--methods",
                       "all_floor", "--out", str(tmp_path / "pool"), "--quiet"])
    assert status == 2
    assert "among the first 3" in capsys.readouterr().err
