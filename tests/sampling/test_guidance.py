"""Classifier-free guidance: closed form, s = 0, one batched call, the null condition."""

from __future__ import annotations

import pytest
import torch

from flatlands.sampling import CountedFunction, classifier_free_guidance, null_condition


def _network(signal, time, condition):
    """A hand-made 'network': depends on x, t and the condition."""
    return 2.0 * signal + time[:, None, None, None] + condition.sum(dim=1, keepdim=True)


def _inputs():
    generator = torch.Generator().manual_seed(0)
    signal = torch.randn((3, 1, 5, 5), generator=generator)
    time = torch.rand(3, generator=generator)
    condition = (torch.rand((3, 2, 5, 5), generator=generator) > 0.5).float()
    return signal, time, condition


def test_guidance_is_one_plus_s_conditional_minus_s_null_in_one_call():
    signal, time, condition = _inputs()
    counted = CountedFunction(_network)
    guided = classifier_free_guidance(counted, 2.0)(signal, time, condition)
    expected = 3.0 * _network(signal, time, condition) - 2.0 * _network(
        signal, time, torch.zeros_like(condition))
    torch.testing.assert_close(guided, expected)
    assert counted.calls == 1 and counted.rows == 6  # conditional and null rows together


def test_scale_zero_is_the_conditional_model_alone():
    signal, time, condition = _inputs()
    counted = CountedFunction(_network)
    guided = classifier_free_guidance(counted, 0.0)(signal, time, condition)
    torch.testing.assert_close(guided, _network(signal, time, condition))
    assert counted.rows == 3


def test_null_condition_is_zero_and_negative_scales_are_refused():
    assert torch.equal(null_condition(torch.ones(2, 2, 3, 3)), torch.zeros(2, 2, 3, 3))
    with pytest.raises(ValueError, match="guidance"):
        classifier_free_guidance(_network, -1.0)
