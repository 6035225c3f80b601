"""DDIM and Heun against networks whose exact answer is known in closed form."""

from __future__ import annotations

import math

import pytest
import torch

from flatlands.sampling import (
    CosineSchedule,
    CountedFunction,
    EvidenceClamp,
    ddim_sample,
    ddim_timesteps,
    euler_solve,
    heun_solve,
)


def _one_example(seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.where(torch.rand((2, 1, 8, 8), generator=generator) > 0.5, 1.0, -1.0)


def optimal_noise_prediction(example: torch.Tensor, alpha_bar: torch.Tensor):
    """The exact eps of a data set holding only ``example``: (x - sqrt(a) x*) / sqrt(1 - a)."""

    def predict(signal: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        step = torch.round(time * alpha_bar.shape[0]).long()
        a = alpha_bar[step][:, None, None, None]  # float64, like the sampler's update
        return (signal.double() - a.sqrt() * example.double()) / (1 - a).sqrt()

    return predict


@pytest.mark.parametrize("steps", [1, 5, 50])
def test_ddim_with_the_optimal_denoiser_of_one_example_returns_that_example(steps):
    example = _one_example()
    alpha_bar = CosineSchedule(1000).alpha_bar()
    noise = torch.randn(example.shape, generator=torch.Generator().manual_seed(1))
    counted = CountedFunction(optimal_noise_prediction(example, alpha_bar))
    result = ddim_sample(counted, noise, alpha_bar, ddim_timesteps(1000, steps))
    torch.testing.assert_close(result, example, atol=1e-4, rtol=0)
    assert counted.calls == steps  # one evaluation per DDIM step


def optimal_velocity_prediction(example: torch.Tensor, alpha_bar: torch.Tensor):
    """The exact v = sqrt(a) eps - sqrt(1 - a) x* of a data set holding only ``example``."""
    noise_of = optimal_noise_prediction(example, alpha_bar)

    def predict(signal: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        step = torch.round(time * alpha_bar.shape[0]).long()
        a = alpha_bar[step][:, None, None, None]
        return a.sqrt() * noise_of(signal, time) - (1 - a).sqrt() * example.double()

    return predict


@pytest.mark.parametrize("steps", [1, 5, 50])
def test_ddim_on_the_optimal_velocity_of_one_example_returns_that_example(steps):
    example = _one_example(3)
    alpha_bar = CosineSchedule(1000).alpha_bar()
    noise = torch.randn(example.shape, generator=torch.Generator().manual_seed(4))
    predict = optimal_velocity_prediction(example, alpha_bar)
    result = ddim_sample(predict, noise, alpha_bar, ddim_timesteps(1000, steps),
                         prediction="v")
    torch.testing.assert_close(result, example, atol=1e-4, rtol=0)
    if steps == 1:  # read as a noise prediction, the one step from T - 1 lands elsewhere
        wrong = ddim_sample(predict, noise, alpha_bar, ddim_timesteps(1000, steps))
        assert float((wrong - example).abs().max()) > 0.5
    with pytest.raises(ValueError, match="prediction"):
        ddim_sample(predict, noise, alpha_bar, ddim_timesteps(1000, steps), prediction="x0")


def test_one_ddim_step_is_the_hand_worked_update():
    alpha_bar = torch.tensor([0.9, 0.5, 0.2], dtype=torch.float64)
    signal = torch.tensor([[[[0.3]]]])

    def constant(signal, time):
        return torch.full_like(signal, 0.4)

    # steps 2 -> 1: x0 = (0.3 - sqrt(0.8) 0.4) / sqrt(0.2); x' = sqrt(.5) x0 + sqrt(.5) 0.4
    denoised = (0.3 - math.sqrt(0.8) * 0.4) / math.sqrt(0.2)
    expected = math.sqrt(0.5) * max(denoised, -1.0) + math.sqrt(0.5) * 0.4
    result = ddim_sample(constant, signal, alpha_bar, torch.tensor([2]))
    # a single step ends at a' = 1: the clipped x0 itself
    assert float(result) == pytest.approx(max(min(denoised, 1.0), -1.0), abs=1e-6)
    two = ddim_sample(constant, signal, alpha_bar, torch.tensor([2, 1]), clip_denoised=False)
    second = (expected - math.sqrt(0.5) * 0.4) / math.sqrt(0.5)
    assert float(two) == pytest.approx(second, abs=1e-6)


def test_ddim_clamping_keeps_the_observed_cells_on_the_noised_evidence_and_ends_on_it():
    example = _one_example()
    alpha_bar = CosineSchedule(1000).alpha_bar()
    noise = torch.randn(example.shape, generator=torch.Generator().manual_seed(2))
    observed = torch.zeros_like(example, dtype=torch.bool)
    observed[..., :4] = True
    seen: list[torch.Tensor] = []

    def recording(signal, time):
        seen.append((signal.clone(), time.clone()))
        return optimal_noise_prediction(example, alpha_bar)(signal, time)

    clamp = EvidenceClamp(example, observed, noise)
    result = ddim_sample(recording, noise, alpha_bar, ddim_timesteps(1000, 10), clamp)
    for signal, time in seen:
        a = alpha_bar[round(float(time[0]) * 1000)].float()
        expected = a.sqrt() * example + (1 - a).sqrt() * noise
        torch.testing.assert_close(signal[observed], expected[observed])
    assert torch.equal(result[observed], example[observed])


def test_heun_integrates_a_constant_velocity_exactly():
    start = torch.randn((3, 1, 4, 4), generator=torch.Generator().manual_seed(0))
    velocity = torch.randn_like(start)
    counted = CountedFunction(lambda signal, time: velocity)
    result = heun_solve(counted, start, steps=7)
    torch.testing.assert_close(result, start + velocity)
    assert counted.calls == 14  # two stages per step


def gaussian_velocity(mean: float, std: float):
    """Marginal velocity of the OT path from N(0, 1) to N(mean, std^2): with
    sigma_t = sqrt((1 - t)^2 + t^2 std^2), v = mean + sigma_t' / sigma_t (x - t mean)."""

    def velocity(signal, time):
        t = time.double()[:, None, None, None]
        sigma = torch.sqrt((1 - t) ** 2 + (t * std) ** 2)
        sigma_dot = (-(1 - t) + t * std**2) / sigma
        return (mean + sigma_dot / sigma * (signal.double() - t * mean)).float()

    return velocity


def test_heun_follows_the_gaussian_flow_to_its_closed_form_end_with_second_order_error():
    # the flow of a Gaussian path is x_t = t mean + sigma_t x_0, so x_1 = mean + std x_0
    mean, std = 0.7, 0.3
    start = torch.randn((4, 1, 8, 8), generator=torch.Generator().manual_seed(3))
    exact = mean + std * start
    errors = [float((heun_solve(gaussian_velocity(mean, std), start, n) - exact).abs().max())
              for n in (10, 20, 40)]
    assert errors[-1] < 1e-3
    assert 3.0 < errors[0] / errors[1] < 5.0 and 3.0 < errors[1] / errors[2] < 5.0  # O(h^2)


def test_heun_clamping_puts_observed_cells_on_the_path_of_their_own_noise():
    start = torch.randn((2, 1, 4, 4), generator=torch.Generator().manual_seed(4))
    evidence = torch.where(torch.rand_like(start) > 0.5, 1.0, -1.0)
    observed = torch.rand_like(start) > 0.5
    stages: list[tuple[torch.Tensor, float]] = []

    def velocity(signal, time):
        stages.append((signal.clone(), float(time[0])))
        return torch.zeros_like(signal)  # the free cells stay where they are

    result = heun_solve(velocity, start, 4, EvidenceClamp(evidence, observed, start))
    for signal, time in stages:
        path = (1 - time) * start + time * evidence
        torch.testing.assert_close(signal[observed], path[observed])
        torch.testing.assert_close(signal[~observed], start[~observed])
    assert torch.equal(result[observed], evidence[observed])
    assert [time for _, time in stages] == pytest.approx([0, .25, .25, .5, .5, .75, .75, 1.0])


def test_a_clipped_x0_carries_its_own_noise_into_the_next_step():
    alpha_bar = torch.tensor([0.9, 0.5, 0.2], dtype=torch.float64)
    seen: list[float] = []

    def constant(signal, time):
        seen.append(float(signal))
        return torch.full_like(signal, -2.0)

    ddim_sample(constant, torch.tensor([[[[0.3]]]]), alpha_bar, torch.tensor([2, 1]))
    # x0 = (0.3 + sqrt(.8) 2) / sqrt(.2) = 4.67 -> clipped to 1; its noise
    # eps' = (0.3 - sqrt(.2)) / sqrt(.8); x' = sqrt(.5) 1 + sqrt(.5) eps'
    noise = (0.3 - math.sqrt(0.2)) / math.sqrt(0.8)
    assert seen[1] == pytest.approx(math.sqrt(0.5) * (1 + noise), abs=1e-6)


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_euler_is_exact_on_the_straight_line_to_one_example_in_steps_evaluations(steps):
    # the OT velocity towards one example e is (e - x) / (1 - t): constant (e - z) along the
    # straight path, so even one Euler step lands on e
    start = torch.randn((2, 1, 4, 4), generator=torch.Generator().manual_seed(5))
    target = torch.where(torch.rand_like(start) > 0.5, 1.0, -1.0)
    counted = CountedFunction(lambda signal, time: (target - signal)
                              / (1 - time.double()[:, None, None, None]).float())
    torch.testing.assert_close(euler_solve(counted, start, steps), target)
    assert counted.calls == steps


def test_euler_follows_the_gaussian_flow_with_first_order_error():
    mean, std = 0.7, 0.3
    start = torch.randn((4, 1, 8, 8), generator=torch.Generator().manual_seed(3))
    exact = mean + std * start
    errors = [float((euler_solve(gaussian_velocity(mean, std), start, n) - exact).abs().max())
              for n in (20, 40, 80)]
    assert 1.6 < errors[0] / errors[1] < 2.5 and 1.6 < errors[1] / errors[2] < 2.5  # O(h)


def test_euler_clamping_puts_observed_cells_on_their_path_after_every_step():
    start = torch.randn((2, 1, 4, 4), generator=torch.Generator().manual_seed(4))
    evidence = torch.where(torch.rand_like(start) > 0.5, 1.0, -1.0)
    observed = torch.rand_like(start) > 0.5
    times: list[float] = []

    def velocity(signal, time):
        now = float(time[0])
        times.append(now)
        path = (1 - now) * start + now * evidence
        torch.testing.assert_close(signal[observed], path[observed])
        return torch.ones_like(signal)

    result = euler_solve(velocity, start, 4, EvidenceClamp(evidence, observed, start))
    assert times == pytest.approx([0, .25, .5, .75])
    assert torch.equal(result[observed], evidence[observed])
    torch.testing.assert_close(result[~observed], start[~observed] + 1)
    with pytest.raises(ValueError, match="Euler steps must be >= 1"):
        euler_solve(velocity, start, 0)
