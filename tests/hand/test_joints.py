import numpy as np
import pytest
import torch

from hoikit.hand import HandModel
from hoikit.hand.joints import (
    KEYPOINT_NAMES, KEYPOINT_ORDERS, KEYPOINT_PARENTS, SKELETON_TO_KEYPOINT, from_hoikit, join_two_hands,
    split_two_hands, to_hoikit,
)


def labelled():
    """Keypoints whose x coordinate is the hoikit index, so every reordering can be read off."""
    x = np.zeros((21, 3))
    x[:, 0] = np.arange(21)
    return x


@pytest.mark.parametrize("order", sorted(KEYPOINT_ORDERS))
def test_round_trips(order):
    x = torch.randn(4, 21, 3)
    assert torch.equal(to_hoikit(from_hoikit(x, order), order), x)
    assert torch.equal(from_hoikit(to_hoikit(x, order), order), x)
    assert sorted(KEYPOINT_ORDERS[order]) == list(range(21))


def test_known_examples():
    x = labelled()
    rhd = from_hoikit(x, "rhd")
    assert rhd[1, 0] == KEYPOINT_NAMES.index("thumb_tip") and rhd[4, 0] == KEYPOINT_NAMES.index("thumb_cmc")
    assert rhd[5, 0] == KEYPOINT_NAMES.index("index_tip") and rhd[20, 0] == KEYPOINT_NAMES.index("little_mcp")
    ih = from_hoikit(x, "interhand")
    assert ih[0, 0] == 4 and ih[3, 0] == 1 and ih[20, 0] == 0  # thumb tip first, wrist last
    mano = from_hoikit(x, "mano")
    # MANO: wrist, index1..3, middle1..3, little1..3, ring1..3, thumb1..3, tips thumb..little.
    assert mano[1, 0] == KEYPOINT_NAMES.index("index_mcp") and mano[7, 0] == KEYPOINT_NAMES.index("little_mcp")
    assert mano[13, 0] == KEYPOINT_NAMES.index("thumb_cmc") and mano[16, 0] == KEYPOINT_NAMES.index("thumb_tip")
    assert mano[19, 0] == KEYPOINT_NAMES.index("ring_tip") and mano[20, 0] == KEYPOINT_NAMES.index("little_tip")
    assert np.array_equal(from_hoikit(x, "ho3d"), mano)
    assert np.array_equal(from_hoikit(x, "dexycb"), x)


def test_mano_order_matches_the_hand_model():
    hand = HandModel()
    out = hand(0.3 * torch.randn(2, 48))
    mano21 = torch.cat([out.transforms[:, :, :3, 3], out.vertices[:, hand.tip_vertex_ids]], 1)
    assert torch.allclose(to_hoikit(mano21, "mano"), out.joints)
    assert list(SKELETON_TO_KEYPOINT) == [KEYPOINT_ORDERS["mano"].index(k) for k in range(21)]
    # Parents point at the previous joint of the same finger (or the wrist).
    for k, p in enumerate(KEYPOINT_PARENTS[1:], start=1):
        assert p == 0 if (k - 1) % 4 == 0 else p == k - 1


def test_two_hand_layouts():
    right, left = torch.randn(3, 21, 3), torch.randn(3, 21, 3)
    for order, first in (("rhd", "left"), ("interhand", "right")):
        both = join_two_hands(right, left, order)
        assert both.shape == (3, 42, 3)
        head = right if first == "right" else left
        assert torch.equal(both[:, :21], from_hoikit(head, order))
        split = split_two_hands(both, order)
        assert torch.equal(split["right"], right) and torch.equal(split["left"], left)
    with pytest.raises(ValueError, match="42"):
        split_two_hands(right, "rhd")
    with pytest.raises(ValueError, match="unknown keypoint order"):
        to_hoikit(right, "stb3")
