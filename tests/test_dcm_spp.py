"""``dcm-spp``: known answers on small noisy stacks (issue 23, item 5)."""

import numpy as np
import pytest
from test_noisy import synthetic_stack

from bench.run import registry
from dcm.spp import edge_pixels
from oracle.errors import SamplerError
from oracle.noisy import NoisyStack, NoisyStackOracle

K, N_SPP = 8, 4


def _bound(stack, spec="dcm-spp", seed=0, **kw):
    oracle = NoisyStackOracle(stack, **kw)
    return registry.make_sampler(spec).bind(oracle, seed=seed), oracle


def _spend(s, o, pixel_passes):
    """Drive as ``dcm-bench run`` does: a sample budget, then steps until it is spent."""
    o.sample_budget = pixel_passes * o.spp_per_pass
    for _ in range(50):
        k = (o.sample_budget - o.n_samples) // o.spp_per_pass
        if s.finished or k <= 0:
            break
        s.step(k)


def _flat_stack(shape=(16, 24)):
    """A constant, noise-free stack without ids or lines: no edges, equal errors."""
    passes = np.full((K,) + shape + (3,), 0.5, np.float32)
    return NoisyStack(passes, N_SPP, passes[0])


def test_without_edges_it_spends_passes_as_uniform_and_to_the_pass():
    stack = _flat_stack()
    s, o = _bound(stack, "dcm-spp[edge_share=0]")
    N = o.n_pixels
    P = 3 * N + 37
    _spend(s, o, P)
    assert o.n_samples == P * N_SPP
    assert not s.edge.any()
    p = s.passes
    assert p.min() == 3 and p.max() == 4 and int(p.sum()) == P


def test_at_100_percent_it_is_exactly_the_mean_of_every_pass():
    stack = synthetic_stack((17, 23), K=K, n=N_SPP)[0]
    s, o = _bound(stack)
    _spend(s, o, K * o.n_pixels)
    assert s.finished and (s.passes == K).all()
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(K))


def test_edge_share_one_puts_every_extra_pass_on_edge_blocks():
    stack = synthetic_stack((40, 48), K=K, n=N_SPP)[0]
    s, o = _bound(stack, "dcm-spp[edge_share=1,contrast=false]")
    N = o.n_pixels
    _spend(s, o, 2 * N + 200)
    # The id block [10:20, 12:24] and its line make edges; every extra pass is on an edge pixel.
    assert s.edge.any() and not s.edge.all()
    extra = s.passes - 2
    assert int(extra.sum()) == 200
    assert (extra[~s.edge] == 0).all()
    assert s.edge[10, 12] and not s.edge[39, 0]


def test_edge_pixels_from_ids_lines_and_corner_contrast():
    H, W = 17, 17
    flat = np.ones((H, W))
    assert not edge_pixels(flat, (H, W)).any()
    ids = np.zeros((H, W), np.uint32)
    ids[:, 12:] = 1  # a change inside the right column of blocks only
    e = edge_pixels(flat, (H, W), ids=ids, contrast=False)
    assert e[:, 8:].all() and not e[:, :8].any()
    lines = np.zeros((H, W), bool)
    lines[2, 2] = True
    e = edge_pixels(flat, (H, W), lines=lines)
    assert e[:9, :9].all() and not e[9:, :].any() and not e[:, 9:].any()
    step = flat.copy()
    step[:, 16] = 3.0  # only the right corners of the right blocks see it
    e = edge_pixels(step, (H, W))
    assert e[:, 8:].all() and not e[:, :8].any()
    assert not edge_pixels(step, (H, W), contrast=False).any()


def test_refuses_more_passes_than_the_stack_has():
    stack = _flat_stack()
    with pytest.raises(SamplerError, match="beyond the oracle"):
        _bound(stack, f"dcm-spp[max_passes={K + 1}]")
