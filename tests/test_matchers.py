"""Matchers on descriptor sets whose correct matches are known by construction."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from einexus.models.matchers import (
    cosine_similarity,
    dual_softmax,
    dual_softmax_mnn,
    dual_softmax_mnn_batched,
    mutual_nearest_neighbours,
    mutual_nearest_neighbours_batched,
)

SINGLE = [mutual_nearest_neighbours, dual_softmax_mnn]


def _unit(n: int, d: int, seed: int) -> torch.Tensor:
    return F.normalize(torch.randn(n, d, generator=torch.Generator().manual_seed(seed)), dim=-1)


@pytest.mark.parametrize("fn", SINGLE)
def test_identity_matches_i_to_i(fn):
    desc = _unit(20, 32, 0)
    out = fn(desc, desc)
    assert out["matches"].dtype == torch.long and out["matches"].shape == (20, 2)
    assert torch.equal(out["matches"], torch.arange(20)[:, None].expand(20, 2))
    assert out["scores"].shape == (20,)


@pytest.mark.parametrize("fn", SINGLE)
def test_permutation_is_recovered(fn):
    desc0 = _unit(25, 16, 1)
    perm = torch.randperm(25, generator=torch.Generator().manual_seed(7))
    desc1 = 3.0 * desc0[perm]  # scale must not matter: cosine similarity
    out = fn(desc0, desc1)
    m = out["matches"]
    assert len(m) == 25
    assert torch.equal(perm[m[:, 1]], m[:, 0])  # desc1[j] = desc0[perm[j]] -> (perm[j], j)


def _non_mutual() -> tuple[torch.Tensor, torch.Tensor]:
    # Rows 0 and 1 both prefer column 0; column 0 prefers row 0; column 1 prefers row 1, whose own
    # favourite is column 0: only (0, 0) is mutual.
    desc1 = torch.eye(2)
    desc0 = F.normalize(torch.tensor([[1.0, 0.0], [0.9, 0.3]]), dim=-1)
    return desc0, desc1


@pytest.mark.parametrize("fn", SINGLE)
def test_non_mutual_pair_is_dropped(fn):
    desc0, desc1 = _non_mutual()
    out = fn(desc0, desc1)
    assert out["matches"].tolist() == [[0, 0]]


def test_mnn_score_is_cosine_and_threshold():
    desc0, desc1 = _non_mutual()
    desc0 = torch.cat([desc0, F.normalize(torch.tensor([[0.6, 0.8]]), dim=-1)])  # row 2 <-> col 1, cos 0.8
    out = mutual_nearest_neighbours(desc0, desc1)
    assert out["matches"].tolist() == [[0, 0], [2, 1]]
    assert torch.allclose(out["scores"], torch.tensor([1.0, 0.8]))
    strict = mutual_nearest_neighbours(desc0, desc1, threshold=0.9)
    assert strict["matches"].tolist() == [[0, 0]]
    # Unnormalised inputs give the same answer: the similarity is the cosine, not the dot product.
    scaled = mutual_nearest_neighbours(
        desc0 * torch.tensor([[2.0], [5.0], [0.5]]), desc1 * torch.tensor([[1.0], [7.0]])
    )
    assert scaled["matches"].tolist() == [[0, 0], [2, 1]]
    assert torch.allclose(scaled["scores"], torch.tensor([1.0, 0.8]))


@pytest.mark.parametrize("fn", SINGLE)
@pytest.mark.parametrize(("n", "m"), [(0, 5), (5, 0), (0, 0)])
def test_empty_inputs(fn, n, m):
    out = fn(torch.randn(n, 8), torch.randn(m, 8))
    assert out["matches"].shape == (0, 2) and out["matches"].dtype == torch.long
    assert out["scores"].shape == (0,)


@pytest.mark.parametrize("fn", [mutual_nearest_neighbours_batched, dual_softmax_mnn_batched])
def test_batched_empty(fn):
    out = fn(torch.randn(2, 0, 8), torch.randn(2, 4, 8))
    assert out["matches0"].shape == (2, 0)
    assert torch.equal(out["matches1"], torch.full((2, 4), -1))
    assert [len(x) for x in out["matches"]] == [0, 0]


@pytest.mark.parametrize("fn", [mutual_nearest_neighbours_batched, dual_softmax_mnn_batched])
def test_masks_exclude_padded_points(fn):
    real = _unit(6, 16, 3)
    # Image 0 has 6 real points + 2 pads, image 1 has 4 real + 4 pads. Pads duplicate real descriptors
    # so that, unmasked, they would steal matches (ties go to the lower index, so put pads first).
    desc0 = torch.stack([torch.cat([real[:2], real]), torch.cat([real[:2], real])])  # [2, 8, 16]
    desc1 = torch.stack([torch.cat([real, real[:2]]), torch.cat([real[:4], real[:4]])])
    mask0 = torch.tensor([[False, False] + [True] * 6] * 2)
    mask1 = torch.tensor([[True] * 6 + [False, False], [True] * 4 + [False] * 4])
    out = fn(desc0, desc1, mask0=mask0, mask1=mask1)
    assert out["matches"][0].tolist() == [[2 + i, i] for i in range(6)]
    assert out["matches"][1].tolist() == [[2 + i, i] for i in range(4)]
    assert torch.equal(out["matches1"][0], torch.tensor([2, 3, 4, 5, 6, 7, -1, -1]))
    assert torch.equal(out["matches0"][1], torch.tensor([-1, -1, 0, 1, 2, 3, -1, -1]))
    assert (out["matching_scores0"][~mask0] == 0).all()
    unmasked = fn(desc0, desc1)
    assert unmasked["matches"][0].tolist() != out["matches"][0].tolist()


def test_single_pair_masks():
    desc = _unit(5, 8, 4)
    out = dual_softmax_mnn(desc, desc, mask0=torch.tensor([True, False, True, True, False]))
    assert out["matches"].tolist() == [[0, 0], [2, 2], [3, 3]]


def test_dual_softmax_matches_numpy_and_ignores_masked_mass():
    d0, d1 = _unit(4, 8, 5), _unit(6, 8, 6)
    s = (d0 @ d1.T).numpy().astype(np.float64) / 0.1
    e = np.exp(s - s.max())
    expected = (e / e.sum(0, keepdims=True)) * (e / e.sum(1, keepdims=True))
    p = dual_softmax(cosine_similarity(d0, d1)[None], 0.1)[0]
    assert np.allclose(p.numpy(), expected, atol=1e-6)
    mask1 = torch.tensor([[True, True, True, False, True, False]])
    pm = dual_softmax(cosine_similarity(d0, d1)[None], 0.1, mask1=mask1)[0].numpy()
    keep = mask1[0].numpy()
    es = e[:, keep]
    expected_m = (es / es.sum(0, keepdims=True)) * (es / es.sum(1, keepdims=True))
    assert np.allclose(pm[:, keep], expected_m, atol=1e-6)
    assert (pm[:, ~keep] == 0).all() and np.isfinite(pm).all()


def test_dual_softmax_threshold_drops_weak_matches():
    # Row 0 / col 0: one clear partner. Rows 1, 2 and cols 1, 2 are near-duplicates: (1, 1) stays
    # mutual but its probability is split, so it is weak.
    desc0 = F.normalize(torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.2], [0.0, 1.0, 0.25]]), dim=-1)
    desc1 = F.normalize(torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.21], [0.0, 1.0, 0.3]]), dim=-1)
    loose = dual_softmax_mnn(desc0, desc1, temperature=0.1, threshold=0.0)
    pairs = loose["matches"].tolist()
    assert [0, 0] in pairs and len(pairs) >= 2
    conf = dict(zip(map(tuple, pairs), loose["scores"].tolist(), strict=True))
    assert conf[(0, 0)] > 0.9
    weak = [c for p, c in conf.items() if p != (0, 0)]
    assert max(weak) < 0.5
    cut = 0.5 * (conf[(0, 0)] + max(weak))
    strict = dual_softmax_mnn(desc0, desc1, temperature=0.1, threshold=cut)
    assert strict["matches"].tolist() == [[0, 0]]
    assert torch.allclose(strict["scores"], torch.tensor([conf[(0, 0)]]))


def test_dual_softmax_score_is_probability_product():
    desc = _unit(5, 8, 8)
    out = dual_softmax_mnn(desc, desc, temperature=0.05)
    p = dual_softmax(cosine_similarity(desc, desc)[None], 0.05)[0]
    assert torch.allclose(out["scores"], p.diagonal())
    assert ((out["scores"] > 0) & (out["scores"] <= 1)).all()


def test_batched_agrees_with_single():
    d0 = torch.stack([_unit(7, 16, 10), _unit(7, 16, 11)])
    d1 = torch.stack([_unit(9, 16, 12), _unit(9, 16, 13)])
    d1[0, 3] = d0[0, 5]
    d1[1, 0] = d0[1, 2]
    for batched, single in [
        (mutual_nearest_neighbours_batched, mutual_nearest_neighbours),
        (dual_softmax_mnn_batched, dual_softmax_mnn),
    ]:
        out = batched(d0, d1)
        for b in range(2):
            ref = single(d0[b], d1[b])
            assert torch.equal(out["matches"][b], ref["matches"])
            assert torch.allclose(out["scores"][b], ref["scores"])
            i, j = out["matches"][b].T
            assert torch.equal(out["matches0"][b, i], j) and torch.equal(out["matches1"][b, j], i)
            assert (out["matches0"][b] >= 0).sum() == len(i) == (out["matches1"][b] >= 0).sum()


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        mutual_nearest_neighbours(torch.randn(3, 4), torch.randn(3, 5))
    with pytest.raises(ValueError):
        dual_softmax_mnn(torch.randn(1, 3, 4), torch.randn(1, 3, 4))
    with pytest.raises(ValueError):
        dual_softmax(torch.randn(1, 2, 2), temperature=0.0)
