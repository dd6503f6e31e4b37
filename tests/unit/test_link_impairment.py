"""Injected link delay and loss: deterministic, bounded, and validated."""

import pytest

from formation_ctrl.core.controller_core import LinkImpairment
from formation_ctrl.core.errors import FormationError


def test_no_impairment_uses_the_current_step_and_loses_nothing():
    links = LinkImpairment()
    assert not links.active
    assert all(links.source_step(1, 2, k) == k for k in range(100))


@pytest.mark.parametrize('delay', [1, 3, 10])
def test_a_delay_uses_the_error_of_that_many_steps_earlier(delay):
    links = LinkImpairment(delay_steps=delay)
    assert [links.source_step(2, 1, k) for k in range(delay + 3)] == ([None] * delay + [0, 1, 2])


def test_losses_are_deterministic_and_near_their_probability():
    a = LinkImpairment(loss=0.3, seed=5)
    b = LinkImpairment(loss=0.3, seed=5)
    draws = [a.lost(1, 2, k) for k in range(20000)]
    assert draws == [b.lost(1, 2, k) for k in range(20000)]
    assert abs(sum(draws) / len(draws) - 0.3) < 0.02
    other_seed = [LinkImpairment(loss=0.3, seed=6).lost(1, 2, k) for k in range(20000)]
    assert other_seed != draws


def test_a_lost_message_is_replaced_by_the_newest_earlier_one_that_arrived():
    links = LinkImpairment(delay_steps=1, loss=0.5, seed=1)
    for k in range(1, 500):
        s = links.source_step(3, 2, k)
        if s is None:
            continue
        assert s <= k - 1 and not links.lost(3, 2, s)
        assert all(links.lost(3, 2, m) for m in range(s + 1, k))


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'delay_steps': -1}, 'delay_steps must be in'),
        ({'delay_steps': 50}, 'delay_steps must be in'),
        ({'delay_steps': 1.5}, 'delay_steps must be an integer'),
        ({'loss': 1.0}, 'loss must be in'),
        ({'loss': -0.1}, 'loss must be in'),
        ({'loss': float('nan')}, 'loss must be in'),
    ],
)
def test_bad_impairment_settings_are_rejected_naming_the_field(kwargs, match):
    with pytest.raises(FormationError, match=match):
        LinkImpairment(**kwargs)
