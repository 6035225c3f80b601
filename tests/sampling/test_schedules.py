"""Cosine noise schedule and DDIM time steps against their closed forms."""

from __future__ import annotations

import math

import pytest
import torch

from flatlands.sampling import CosineSchedule, ddim_timesteps


def test_cosine_alpha_bar_matches_the_closed_form_where_betas_are_not_clipped():
    schedule = CosineSchedule(steps=1000, offset=0.008)
    alpha_bar = schedule.alpha_bar()
    assert alpha_bar.shape == (1000,)

    def f(t: float) -> float:
        return math.cos((t / 1000 + 0.008) / 1.008 * math.pi / 2) ** 2

    # alpha_bar[t] is the signal fraction after step t + 1 of the forward process
    for step in (0, 10, 250, 500, 900):
        assert float(alpha_bar[step]) == pytest.approx(f(step + 1) / f(0), rel=1e-9)
    assert torch.all(alpha_bar[1:] < alpha_bar[:-1])
    assert 0 < float(alpha_bar[-1]) < 1e-4  # almost pure noise at T - 1


def test_clipped_betas_never_exceed_the_cap():
    alpha_bar = CosineSchedule(steps=50).alpha_bar()
    betas = 1 - alpha_bar[1:] / alpha_bar[:-1]
    assert float(betas.max()) <= 0.999 + 1e-12


def test_ddim_timesteps_run_from_the_last_time_to_zero_evenly():
    assert ddim_timesteps(1000, 5).tolist() == [999, 749, 500, 250, 0]
    assert ddim_timesteps(1000, 1).tolist() == [999]
    steps = ddim_timesteps(1000, 50)
    assert len(steps) == 50 and len(set(steps.tolist())) == 50
    assert steps[0] == 999 and steps[-1] == 0
    with pytest.raises(ValueError, match="DDIM steps"):
        ddim_timesteps(1000, 0)
