"""``fm_residual_distilled``: progressive distillation of ``fm_residual`` into 2 Euler steps."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr

import numpy as np
import pytest
import torch
from tests.methods.test_residual import TINY_DENOISER, TINY_UNET, _observation

from flatlands.cli import main
from flatlands.inference.model_folder import load_model
from flatlands.io.release import write_release
from flatlands.methods import create_method
from flatlands.sampling import EvidenceClamp, to_signal
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.distilled import DistilledResidualObjective
from flatlands.training.objectives.masked_bce import UNetObjective
from flatlands.training.objectives.residual import ResidualFMObjective


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    """A tiny fm_residual whose velocity is not 0 (its zero-initialised head randomised)."""
    root = tmp_path_factory.mktemp("distilled")
    torch.manual_seed(1)
    unet_objective = UNetObjective.from_saved(TINY_UNET)
    unet = save_model(root / "unet" / "best", unet_objective, unet_objective.build_modules(),
                      resolution=32)
    torch.manual_seed(2)
    objective = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET,
                                                "mean_model": str(unet)})
    modules = objective.build_modules()
    with torch.no_grad():
        for name, parameter in modules["generator"].denoiser.named_parameters():
            if name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                torch.nn.init.normal_(parameter, std=0.2)
    return {"unet": unet,
            "teacher": save_model(root / "teacher" / "best", objective, modules, resolution=32)}


def _student(teacher_folder, **recipe) -> DistilledResidualObjective:
    return DistilledResidualObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET,
                                                  "teacher": str(teacher_folder),
                                                  "ema_decay": 0.0, **recipe})


def _batch(seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    unobserved = np.zeros((4, 1, 32, 32), dtype=bool)
    unobserved[:, :, 6:26, 4:24] = True
    floor = rng.random((4, 1, 32, 32)) > 0.4
    batch = {"floor": floor, "unobserved": unobserved, "observed_floor": floor & ~unobserved,
             "eval_mask": unobserved, "valid": np.ones_like(floor)}
    return {key: torch.from_numpy(value).float() for key, value in batch.items()}


def test_the_student_starts_as_its_teacher(teacher):
    student = _student(teacher["teacher"]).build_modules()["generator"]
    weights = load_model(teacher["teacher"]).generator.state_dict()
    assert all(torch.equal(student.state_dict()[key], weights[key]) for key in weights)


def test_one_euler_substep_makes_the_target_the_teachers_own_velocity(teacher):
    """Closed form: one Euler step of width h from x with velocity v lands on x + h v, so the
    target (end - x) / h is v on U; a fresh student (= its teacher) has loss 0 there."""
    objective = _student(teacher["teacher"], teacher_substeps=1)
    generator = objective.build_modules()["generator"]
    batch = _batch()
    torch.manual_seed(0)
    assert objective.loss(generator, batch).item() == pytest.approx(0.0, abs=1e-10)


def test_two_substeps_are_the_teachers_two_euler_half_steps(teacher):
    """Brute force: the target is (x after two clamped Euler steps of 1/4 - x) * 2."""
    objective = _student(teacher["teacher"])
    network = load_model(teacher["teacher"]).generator
    batch = _batch(1)
    condition, offset = objective.sampling_condition(network, batch["observed_floor"],
                                                     batch["unobserved"])
    torch.manual_seed(3)
    noise = torch.randn(4, 1, 32, 32)
    clean = to_signal(batch["floor"]) - offset
    time = torch.tensor([0.0, 0.5, 0.0, 0.5])
    signal = (1 - time[:, None, None, None]) * noise + time[:, None, None, None] * clean
    evidence = to_signal(batch["observed_floor"]) - offset
    observed = batch["unobserved"] < 0.5
    target = objective.teacher_velocity(signal, time, condition,
                                        EvidenceClamp(evidence, observed, noise))
    expected = torch.empty_like(signal)
    with torch.no_grad():
        for row in range(4):
            x, t = signal[row:row + 1], float(time[row])
            for _ in range(2):
                x = x + 0.25 * network(x, torch.tensor([t]), condition[row:row + 1])
                t += 0.25
                path = (1 - t) * noise[row:row + 1] + t * evidence[row:row + 1]
                x = torch.where(observed[row:row + 1], path, x)
            expected[row] = (x[0] - signal[row]) * 2
    torch.testing.assert_close(target, expected, atol=1e-5, rtol=1e-5)


def test_training_moves_the_student_towards_the_teacher(teacher):
    objective = _student(teacher["teacher"], teacher_substeps=4)
    modules = objective.build_modules()
    network = modules["generator"]
    optimizer = torch.optim.AdamW([p for p in network.parameters() if p.requires_grad],
                                  lr=3e-4)
    batch = _batch(2)
    before = {name: tensor.clone() for name, tensor in network.state_dict().items()}
    losses = []
    for step in range(8):
        torch.manual_seed(11)  # the same path points every step
        losses.append(objective.training_step(modules, {"generator": optimizer}, batch,
                                              step)["loss"])
    assert losses[-1] < 0.7 * losses[0]
    after = network.state_dict()
    assert all(torch.equal(after[name], before[name]) for name in before
               if name.startswith("mean."))


def test_the_teacher_must_be_a_fitting_fm_residual(teacher):
    with pytest.raises(ValueError, match="unet model, not fm_residual"):
        _student(teacher["unet"]).build_modules()
    wider = DistilledResidualObjective.from_saved({**TINY_DENOISER, "base_channels": 16,
                                                   "mean": TINY_UNET,
                                                   "teacher": str(teacher["teacher"])})
    with pytest.raises(ValueError, match="not the configured"):
        wider.build_modules()
    with pytest.raises(ValueError, match="teacher=FOLDER"):
        DistilledResidualObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET}
                                              ).build_modules()
    with pytest.raises(ValueError, match="teacher_solver"):
        _student(teacher["teacher"], teacher_solver="ddim")


@pytest.fixture(scope="module")
def student_run(teacher, tmp_path_factory):
    """``flatlands train --method fm_residual_distilled`` for 3 steps on a tiny release."""
    root = tmp_path_factory.mktemp("distilled_run")
    rng = np.random.default_rng(6)
    data = root / "release"
    write_release([_observation(f"tr{i}", "train", rng) for i in range(3)]
                  + [_observation(f"te{i}", "test", rng) for i in range(2)], data)
    command = ["train", "--method", "fm_residual_distilled", "--data", str(data),
               "--steps", "3", "--batch-size", "2", "--resolution", "32", "--workers", "0",
               "--device", "cpu", "--quiet", "--model", f"mean={json.dumps(TINY_UNET)}"]
    for field, value in TINY_DENOISER.items():
        command += ["--model", f"{field}={json.dumps(value)}"]
    with redirect_stderr(io.StringIO()) as printed:
        assert main([*command, "--out", str(root / "run"),
                     "--model", f"teacher={teacher['teacher']}"]) == 0
    assert "flatlands train: warning: " in printed.getvalue()
    assert "no val split" in printed.getvalue()
    return {"data": data, "run": root / "run", "command": command, "root": root}


def test_samples_take_two_evaluations_keep_the_evidence_and_repeat(student_run,
                                                                   block_evidence):
    method = create_method("fm_residual_distilled", student_run["run"], device="cpu")
    assert (method.steps, method.solver, method.nfe) == (2, "euler", 2)
    observed_floor, unobserved = block_evidence(2)
    samples = method.complete(observed_floor, unobserved, samples=4, seed=[1, 2])
    assert method.stats.network_rows == 2
    for index in range(2):
        outside = ~unobserved[index]
        for k in range(4):
            assert np.array_equal(samples[index, k][outside], observed_floor[index][outside])
    assert samples[:, :, unobserved[0]].astype(float).var(axis=1).mean() > 0  # they differ
    assert np.array_equal(samples, method.complete(observed_floor, unobserved, samples=4,
                                                   seed=[1, 2]))
    for steps in (1, 4):  # NFE follows the Euler schedule
        other = create_method("fm_residual_distilled", student_run["run"], device="cpu",
                              steps=steps)
        other.complete(observed_floor[:1], unobserved[:1], samples=1, seed=[0])
        assert other.nfe == other.stats.network_rows == steps
    with pytest.raises(ValueError, match="euler"):
        create_method("fm_residual_distilled", student_run["run"], solver="heun")


def test_the_command_line_refuses_a_teacher_of_another_method(student_run, teacher, capsys):
    with pytest.raises(SystemExit) as stopped:
        main([*student_run["command"], "--out", str(student_run["root"] / "bad"),
              "--model", f"teacher={teacher['unet']}"])
    assert stopped.value.code == 2
    assert "not fm_residual" in capsys.readouterr().err
    saved = json.loads((student_run["run"] / "last" / "config.json").read_text())
    assert saved["method"] == "fm_residual_distilled"
    assert saved["model"]["teacher"] == str(teacher["teacher"])
