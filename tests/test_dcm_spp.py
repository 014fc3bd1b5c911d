"""``dcm-spp``: known answers on small noisy stacks (issue 23, item 5)."""

import numpy as np
import pytest
from test_noisy import synthetic_stack

from bench.run import registry
from dcm.spp import edge_pixels, tile_mean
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


def test_tile_mean_is_the_mean_of_each_tile():
    v = np.arange(6 * 5, dtype=np.float64).reshape(6, 5)
    m = tile_mean(v, 4)
    np.testing.assert_allclose(m[0, 0], v[:4, :4].mean())
    np.testing.assert_allclose(m[5, 4], v[4:, 4:].mean())  # the last tile is 2x1
    assert np.unique(m[:4, :4]).size == 1 and m.shape == v.shape


def test_pooled_error_gives_even_passes_in_a_tile_and_more_to_noisy_tiles():
    # Left half noisy, right half quiet, in whole 8x8 tiles: pooled passes are even inside each tile.
    H, W = 16, 32
    rng = np.random.default_rng(0)
    sigma = np.where(np.arange(W) < 16, 0.3, 0.01)[None, :, None].astype(np.float32)
    ref = np.full((H, W, 3), 0.4, np.float32)
    passes = ref[None] + sigma[None] * rng.standard_normal((K, H, W, 3)).astype(np.float32)
    stack = NoisyStack(passes, N_SPP, ref)
    s, o = _bound(stack, "dcm-spp[edge_share=0,pool=true,contrast=false]")
    _spend(s, o, 4 * H * W)
    p = s.passes
    assert int(p.sum()) == 4 * H * W
    tiles = p.reshape(2, 8, 4, 8).transpose(0, 2, 1, 3).reshape(8, 64)
    assert (tiles.max(axis=1) - tiles.min(axis=1) <= 1).all()
    assert p[:, :16].mean() > 2 * p[:, 16:].mean()
