"""The sampler methods behind the completion interface: clamping, seeds, batching, NFE."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flatlands.methods import create_method
from flatlands.methods.samplers import SamplerMethod, sample_noise
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.generative import (
    DiffusionObjective,
    FlowMatchingObjective,
    FMXAttnObjective,
)

TINY = dict(base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1,
            norm_groups=4, attention_heads=2, encoder_channels=8)
RECIPES = {"flow_matching": FlowMatchingObjective, "diffusion": DiffusionObjective,
           "fm_xattn": FMXAttnObjective}


def _save(tmp_path, name: str):
    torch.manual_seed(0)
    objective = RECIPES[name].from_saved(TINY)
    modules = objective.build_modules()
    with torch.no_grad():  # zero-initialised layers would make the network output 0
        for parameter_name, parameter in modules["generator"].named_parameters():
            if parameter_name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                torch.nn.init.normal_(parameter, std=0.2)
    return save_model(tmp_path / name / "best", objective, modules, resolution=32)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("samplers")
    return {name: _save(root, name) for name in RECIPES}


@pytest.mark.parametrize("name", list(RECIPES))
def test_samples_keep_the_evidence_differ_across_seeds_and_repeat_for_a_seed(folders, name,
                                                                            block_evidence):
    method = create_method(name, folders[name], steps=3, device="cpu")
    assert isinstance(method, SamplerMethod) and method.stochastic
    observed_floor, unobserved = block_evidence(3)
    samples = method.complete(observed_floor, unobserved, samples=4, seed=[1, 2, 3])
    assert samples.shape == (3, 4, 256, 256) and samples.dtype == bool
    for index in range(3):
        for k in range(4):
            outside = ~unobserved[index]
            assert np.array_equal(samples[index, k][outside], observed_floor[index][outside])
    # the K samples of an observation differ, and so do other seeds' samples
    assert not np.array_equal(samples[0, 0], samples[0, 1])
    again = method.complete(observed_floor, unobserved, samples=4, seed=[1, 2, 3])
    assert np.array_equal(samples, again)
    other = method.complete(observed_floor, unobserved, samples=4, seed=[7, 8, 9])
    assert not np.array_equal(samples, other)


@pytest.mark.parametrize("name", ["flow_matching", "diffusion"])
def test_batched_and_sequential_sampling_give_the_same_samples(folders, name, block_evidence):
    observed_floor, unobserved = block_evidence(2, seed=1)
    seeds = np.array([11, 12])
    batched = create_method(name, folders[name], steps=2, device="cpu", batch_size=2)
    sequential = create_method(name, folders[name], steps=2, device="cpu", sequential=True)
    one_by_one = create_method(name, folders[name], steps=2, device="cpu", batch_size=1)
    reference = batched.predict(observed_floor, unobserved, 3, seeds)
    np.testing.assert_allclose(sequential.predict(observed_floor, unobserved, 3, seeds),
                               reference, atol=1e-4)
    np.testing.assert_allclose(one_by_one.predict(observed_floor, unobserved, 3, seeds),
                               reference, atol=1e-4)
    # batched: one forward per solver stage for the whole chunk; sequential: 2 per sample
    assert batched.stats.forward_calls == batched.stats.solver_evaluations
    assert sequential.stats.forward_calls == 6 * 2 * sequential.stats.solver_evaluations


@pytest.mark.parametrize("name,steps,per_step", [("flow_matching", 4, 2), ("diffusion", 4, 1),
                                                 ("fm_xattn", 3, 2)])
def test_nfe_is_counted_per_sample(folders, name, steps, per_step, block_evidence):
    observed_floor, unobserved = block_evidence(2)
    method = create_method(name, folders[name], steps=steps, device="cpu")
    method.predict(observed_floor, unobserved, 4, np.array([0, 1]))
    assert method.stats.solver_evaluations == steps * per_step == method.nfe
    assert method.stats.network_rows == 2 * steps * per_step  # guided: conditional + null
    assert method.stats.samples == 8
    unguided = create_method(name, folders[name], steps=steps, guidance=0.0, device="cpu")
    unguided.predict(observed_floor, unobserved, 4, np.array([0, 1]))
    assert unguided.stats.network_rows == steps * per_step


def test_defaults_are_the_papers_sampler_settings(folders):
    assert create_method("diffusion", folders["diffusion"], device="cpu").settings() == {
        "steps": 50, "guidance": 2.0, "nfe": 50}
    assert create_method("flow_matching", folders["flow_matching"], device="cpu").steps == 50
    assert create_method("fm_xattn", folders["fm_xattn"], device="cpu").steps == 25
    with pytest.raises(ValueError, match="guidance"):
        create_method("fm_xattn", folders["fm_xattn"], guidance=-1.0, device="cpu")
    with pytest.raises(ValueError, match="not 'diffusion'"):
        create_method("diffusion", folders["flow_matching"], device="cpu")


def test_noise_comes_from_the_observation_seed_alone():
    noise = sample_noise(np.array([5, 6]), 3, 8)
    assert noise.shape == (2, 3, 1, 8, 8)
    expected = torch.randn((3, 1, 8, 8), generator=torch.Generator().manual_seed(6))
    assert torch.equal(noise[1], expected)


def test_train_then_evaluate_a_sampler_from_the_command_line(tmp_path, capsys):
    import json

    from flatlands.cli import main
    from flatlands.io.release import write_release
    from flatlands.observation import Observation

    rng = np.random.default_rng(3)

    def observation(obs_id: str, split: str) -> Observation:
        floor = np.zeros((256, 256), dtype=bool)
        top, left = rng.integers(0, 64, 2)
        floor[top:top + 180, left:left + 170] = True
        seen = np.zeros((256, 256), dtype=bool)
        seen[140:, 60:200] = True
        valid = np.ones((256, 256), dtype=bool)
        return Observation(obs_id=obs_id, floor=floor, valid=valid,
                           observed_floor=floor & seen, unobserved=valid & ~seen, split=split,
                           source="ScanNet")

    data = tmp_path / "release"
    write_release([observation(f"tr{i}", "train") for i in range(4)]
                  + [observation(f"va{i}", "val") for i in range(2)]
                  + [observation(f"te{i}", "test") for i in range(2)], data)
    run = tmp_path / "fm_run"
    tiny = [f"{key}={json.dumps(value)}" for key, value in TINY.items()]
    assert main(["train", "--method", "fm_xattn", "--data", str(data), "--preset", "cpu",
                 "--out", str(run), "--steps", "3", "--batch-size", "2", "--resolution", "32",
                 "--val-every", "3", "--workers", "0", "--device", "cpu", "--quiet",
                 *[arg for item in tiny for arg in ("--model", item)]]) == 0
    saved = json.loads((run / "best" / "config.json").read_text())
    assert saved["model"]["ema_decay"] == 0.999 and saved["model"]["cross_attention"]
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "fm_xattn", "--checkpoint",
                 str(run), "-K", "2", "--steps", "2", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == 2 and summary["samples"] == 2 and summary["settings"]["nfe"] == 4
    capsys.readouterr()


def test_temperature_scales_the_initial_noise(folders, block_evidence):
    observed_floor, unobserved = block_evidence(2, seed=3)
    seeds = np.array([4, 5])
    default = create_method("flow_matching", folders["flow_matching"], steps=2, device="cpu")
    one = create_method("flow_matching", folders["flow_matching"], steps=2, device="cpu",
                        temperature=1.0)
    np.testing.assert_array_equal(one.predict(observed_floor, unobserved, 2, seeds),
                                  default.predict(observed_floor, unobserved, 2, seeds))
    assert "temperature" not in one.settings()
    # tau = 0: every sample starts at 0, so the K samples and the seeds no longer matter
    cold = create_method("flow_matching", folders["flow_matching"], steps=2, device="cpu",
                         temperature=0.0)
    assert cold.settings()["temperature"] == 0.0 and cold.settings_label() == " [steps 2, T 0]"
    frozen = cold.predict(observed_floor, unobserved, 3, seeds)
    np.testing.assert_array_equal(frozen[:, 0], frozen[:, 2])
    np.testing.assert_array_equal(frozen, cold.predict(observed_floor, unobserved, 3,
                                                       np.array([8, 9])))
    # tau = 0.5 equals sampling from noise halved by hand
    half = create_method("flow_matching", folders["flow_matching"], steps=2, device="cpu",
                         temperature=0.5)
    noise = sample_noise(seeds, 2, 32).flatten(0, 1) * 0.5
    from flatlands.inference.evidence import pool_evidence
    from flatlands.sampling import floor_probability

    observed_r, unobserved_r = pool_evidence(torch.from_numpy(observed_floor)[:, None],
                                             torch.from_numpy(unobserved)[:, None], 8)
    by_hand = half.family.sample(half.model.generator,
                                 observed_r.float().repeat_interleave(2, 0),
                                 unobserved_r.float().repeat_interleave(2, 0), noise, steps=2)
    np.testing.assert_allclose(half.predict(observed_floor, unobserved, 2, seeds),
                               floor_probability(by_hand).reshape(2, 2, 32, 32).numpy(),
                               atol=1e-5)
    with pytest.raises(ValueError, match="temperature"):
        create_method("flow_matching", folders["flow_matching"], temperature=-1.0)


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_the_euler_solver_costs_one_evaluation_per_step(folders, steps, block_evidence):
    observed_floor, unobserved = block_evidence(2)
    method = create_method("flow_matching", folders["flow_matching"], steps=steps,
                           solver="euler", device="cpu")
    samples = method.complete(observed_floor, unobserved, 3, seed=[0, 1])
    assert method.stats.solver_evaluations == steps == method.nfe
    assert method.stats.network_rows == 2 * steps  # guided: conditional + null, one forward
    assert method.stats.forward_calls == steps
    assert method.settings()["solver"] == "euler" and method.settings()["nfe"] == steps
    assert method.settings_label().startswith(" [euler")
    outside = ~unobserved[:, None].repeat(3, axis=1)
    assert np.array_equal(samples[outside], observed_floor[:, None].repeat(3, axis=1)[outside])
    assert not np.array_equal(samples[0, 0], samples[0, 1])
    heun = create_method("flow_matching", folders["flow_matching"], steps=steps, device="cpu")
    assert heun.nfe == 2 * steps and "solver" not in heun.settings()
    assert heun.settings_label() == ("" if steps == 50 else f" [steps {steps}]")


def test_a_solver_the_family_lacks_is_refused(folders):
    with pytest.raises(ValueError, match="diffusion samples with ddim, not 'euler'"):
        create_method("diffusion", folders["diffusion"], solver="euler", device="cpu")
