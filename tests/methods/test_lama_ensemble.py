"""LaMa-Ensemble: loading member folders, the batched (vmap) forward against member-by-member
evaluation, one sample per member, pooling and clamping."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flatlands.inference.evidence import model_input, pool_evidence
from flatlands.methods.lama_ensemble import MEMBER_SEEDS, LamaEnsemble, member_folder
from flatlands.methods.registry import create_method
from flatlands.networks.lama import LamaConfig
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.lama import LamaObjective

RESOLUTION = 64

CONFIG = LamaConfig(
    base_channels=4, n_downsampling=2, n_blocks=1, discriminator_channels=4,
    discriminator_layers=2,
)


def member_modules(seed: int) -> dict[str, torch.nn.Module]:
    """A freshly initialised member with non-trivial BatchNorm statistics (as after training)."""
    torch.manual_seed(seed)
    modules = LamaObjective(CONFIG).build_modules()
    for module in modules["generator"].modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.2, 0.2)
            module.running_var.uniform_(0.5, 2.0)
    return modules


@pytest.fixture(scope="module")
def ensemble_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("lama_ensemble")
    for seed in MEMBER_SEEDS:
        save_model(member_folder(run, seed) / "best", LamaObjective(CONFIG),
                   member_modules(seed), RESOLUTION)
    return run


def evidence(count: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Canonical 256 x 256 evidence: U is a top band plus random blobs, F_obs random floor
    outside U."""
    rng = np.random.default_rng(seed)
    unobserved = np.zeros((count, 256, 256), dtype=bool)
    unobserved[:, :128] = True
    unobserved |= rng.random((count, 256, 256)) < 0.05
    observed_floor = (rng.random((count, 256, 256)) < 0.6) & ~unobserved
    return observed_floor, unobserved


def test_from_checkpoint_loads_every_member_folder_in_order(ensemble_run: Path) -> None:
    ensemble = LamaEnsemble.from_checkpoint(ensemble_run)
    assert ensemble.size == len(MEMBER_SEEDS) == 4
    assert ensemble.resolution == RESOLUTION
    assert isinstance(create_method("lama_ensemble", ensemble_run), LamaEnsemble)
    assert LamaEnsemble.stochastic and LamaEnsemble.needs_checkpoint


def test_a_run_without_members_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="member_"):
        LamaEnsemble.from_checkpoint(tmp_path)


def test_batched_forward_equals_running_each_member_separately(ensemble_run: Path) -> None:
    ensemble = LamaEnsemble.from_checkpoint(ensemble_run)
    observed_floor, unobserved = evidence()
    observed_r, unobserved_r = pool_evidence(
        torch.from_numpy(observed_floor), torch.from_numpy(unobserved), 256 // RESOLUTION
    )
    batched = ensemble.member_probabilities(observed_r, unobserved_r)
    assert batched.shape == (4, 3, 1, RESOLUTION, RESOLUTION)
    objective = LamaObjective(CONFIG)
    for index, seed in enumerate(MEMBER_SEEDS):
        generator = member_modules(seed)["generator"].eval()
        separate = objective.predict(generator, observed_r[:, None], unobserved_r[:, None])
        assert torch.allclose(batched[index], separate, atol=1e-5)
    with torch.no_grad():  # and the members really differ
        logits = [member_modules(seed)["generator"].eval()(model_input(observed_r, unobserved_r))
                  for seed in MEMBER_SEEDS[:2]]
    assert not torch.allclose(logits[0], logits[1])


def test_sample_k_is_member_k_mod_m_at_the_members_resolution(ensemble_run: Path) -> None:
    ensemble = LamaEnsemble.from_checkpoint(ensemble_run)
    observed_floor, unobserved = evidence(count=2)
    seeds = np.array([1, 2], dtype=np.int64)
    four = ensemble.predict(observed_floor, unobserved, 4, seeds)
    assert four.shape == (2, 4, RESOLUTION, RESOLUTION) and four.dtype == np.float32
    for a in range(4):
        for b in range(a + 1, 4):
            assert not np.allclose(four[:, a], four[:, b])  # one distinct map per member
    six = ensemble.predict(observed_floor, unobserved, 6, seeds)
    np.testing.assert_allclose(six[:, :4], four, atol=1e-6)
    np.testing.assert_allclose(six[:, 4:], four[:, :2], atol=1e-6)
    one = ensemble.predict(observed_floor, unobserved, 1, seeds)
    np.testing.assert_allclose(one[:, 0], four[:, 0], atol=1e-6)
    # seeds play no part: the members make the samples
    np.testing.assert_array_equal(ensemble.predict(observed_floor, unobserved, 4, seeds + 7), four)
    # nor does the batching of observations
    one_by_one = LamaEnsemble.from_checkpoint(ensemble_run, batch_size=1, device="cpu")
    np.testing.assert_allclose(one_by_one.predict(observed_floor, unobserved, 4, seeds), four,
                               atol=1e-6)


def test_completions_are_clamped_to_the_evidence(ensemble_run: Path) -> None:
    ensemble = LamaEnsemble.from_checkpoint(ensemble_run)
    observed_floor, unobserved = evidence(count=2, seed=3)
    completions = ensemble.complete(observed_floor, unobserved, samples=4, seed=0)
    assert completions.shape == (2, 4, 256, 256) and completions.dtype == bool
    outside = np.broadcast_to(~unobserved[:, None], completions.shape)
    expected = np.broadcast_to(observed_floor[:, None], completions.shape)
    assert np.array_equal(completions[outside], expected[outside])
    # inside U: the member's probability >= 0.5, nearest-upsampled from 64 x 64
    probabilities = ensemble.predict(observed_floor, unobserved, 4, np.zeros(2, np.int64))
    upsampled = np.repeat(np.repeat(probabilities >= 0.5, 4, axis=-2), 4, axis=-1)
    inside = ~outside
    assert np.array_equal(completions[inside], upsampled[inside])
