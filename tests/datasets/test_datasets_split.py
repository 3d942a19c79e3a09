"""Seeded, grouped 7:2:1 split: exact sizes, reproducibility, stratification, the paper's plain split."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.datasets.split import assign_splits, box_count_strata, parse_ratios
from cropline.errors import ConfigError

PHOTOS = [f"photo{i:03d}" for i in range(400)]


def test_ratios_parse_in_several_spellings():
    assert parse_ratios("7:2:1") == pytest.approx((0.7, 0.2, 0.1))
    assert parse_ratios("0.8,0.2") == pytest.approx((0.8, 0.2, 0.0))
    assert parse_ratios([70, 20, 10]) == pytest.approx((0.7, 0.2, 0.1))
    with pytest.raises(ConfigError):
        parse_ratios("7:-2:1")
    with pytest.raises(ConfigError):
        parse_ratios("a:b")


@pytest.mark.parametrize("seed", range(5))
def test_400_photos_of_9_tiles_split_exactly_2520_720_360(seed):
    split = assign_splits(PHOTOS, [9] * 400, (0.7, 0.2, 0.1), seed)
    assert (np.bincount(split, minlength=3) * 9).tolist() == [2520, 720, 360]


def test_split_is_reproducible_and_independent_of_input_order():
    a = assign_splits(PHOTOS, [9] * 400, (0.7, 0.2, 0.1), 3)
    order = np.random.default_rng(1).permutation(400)
    b = assign_splits([PHOTOS[i] for i in order], [9] * 400, (0.7, 0.2, 0.1), 3)
    np.testing.assert_array_equal(a[order], b)
    c = assign_splits(PHOTOS, [9] * 400, (0.7, 0.2, 0.1), 4)
    assert (a != c).sum() > 50


def test_unequal_groups_stay_within_one_group_of_the_target():
    rng = np.random.default_rng(0)
    sizes = rng.integers(1, 20, 300)
    split = assign_splits([f"g{i}" for i in range(300)], sizes, (0.7, 0.2, 0.1), 0)
    got = np.bincount(split, weights=sizes, minlength=3)
    np.testing.assert_array_less(np.abs(got - sizes.sum() * np.array([0.7, 0.2, 0.1])), sizes.max() + 1)


def test_stratification_spreads_every_box_count_stratum():
    rng = np.random.default_rng(2)
    boxes = np.concatenate([rng.integers(0, 5, 200), rng.integers(40, 60, 200)])  # sparse and dense photos
    strata = box_count_strata(boxes, 4)
    split = assign_splits(PHOTOS, [9] * 400, (0.7, 0.2, 0.1), 0, strata)
    assert (np.bincount(split, minlength=3) * 9).tolist() == [2520, 720, 360]
    for k in range(4):
        share = np.bincount(split[strata == k], minlength=3) / (strata == k).sum()
        np.testing.assert_allclose(share, [0.7, 0.2, 0.1], atol=0.03)
    dense_test_share = (split[boxes >= 40] == 2).mean()
    assert abs(dense_test_share - 0.1) < 0.03


def test_plain_split_over_tiles_lets_photos_straddle_splits():
    """The paper's --no-group split: each tile its own group; most photos end up in more than one split."""
    tiles = [f"{p}__r{r}c{c}" for p in PHOTOS for r in range(3) for c in range(3)]
    split = assign_splits(tiles, [1] * len(tiles), (0.7, 0.2, 0.1), 0)
    assert np.bincount(split, minlength=3).tolist() == [2520, 720, 360]
    per_photo = split.reshape(400, 9)
    assert (per_photo.min(axis=1) != per_photo.max(axis=1)).sum() > 300
