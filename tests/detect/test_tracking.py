"""HandTracker: stable identities, one side per track, duplicates dropped, lifetimes."""

import numpy as np
import pytest
import torch

from hoikit.detect import HandDetection
from hoikit.detect.tracking import HandTracker, TrackerConfig, keypoint_cost

_BASE = np.random.default_rng(0).uniform(0, 100, (21, 2))  # a 100 px "hand"


def _det(centre, side="right", conf=0.9, score=0.9, jitter=0.0, rng=None):
    kp = _BASE - _BASE.mean(0) + np.asarray(centre, float)
    if jitter:
        kp = kp + jitter * rng.standard_normal(kp.shape)
    return HandDetection(torch.as_tensor(kp, dtype=torch.float32), torch.zeros(21, 3), side, score, conf, "test", (480, 640))


def test_identities_stay_with_their_hands_when_detections_come_shuffled_and_the_hands_cross():
    rng = np.random.default_rng(1)
    tr = HandTracker()
    ids = {0: set(), 1: set()}
    for t in range(14):
        # 30 px per frame towards each other, 20 px apart vertically: at the crossing each hand's last
        # position is nearer the other hand's new one (22 against 30 px), so only the velocity keeps the ids
        a = (100 + 30 * t, 240)
        b = (500 - 30 * t, 260)
        dets = [(0, _det(a, jitter=1.0, rng=rng)), (1, _det(b, "left", jitter=1.0, rng=rng))]
        order = rng.permutation(2)
        out = tr.update([dets[i][1] for i in order], t)
        assert len(out) == 2
        for o in out:
            true = 0 if o.detection is dets[0][1] else 1
            ids[true].add(o.track_id)
    assert len(ids[0]) == len(ids[1]) == 1 and ids[0] != ids[1]  # one id per hand over all frames
    sides = {t.track_id: t.side for t in tr.tracks}
    assert sides[ids[0].pop()] == "right" and sides[ids[1].pop()] == "left"


def test_a_track_keeps_one_side_against_flipped_labels():
    rng = np.random.default_rng(2)
    tr = HandTracker()
    sides = []
    for t in range(30):
        flip = t % 4 == 1  # a quarter of the frames say "left", less confidently
        out = tr.update([_det((300 + 3 * t, 200), "left" if flip else "right", conf=0.6 if flip else 0.9, rng=rng)])
        sides.append(out[0].side)
        assert out[0].track_id == 0
    assert set(sides) == {"right"}
    assert tr.tracks[0].side_log_odds == pytest.approx(22 * np.log(9.0) - 8 * np.log(1.5), rel=1e-6)  # t = 1, 5, ..., 29 flipped


def test_duplicates_of_one_hand_are_dropped_and_the_better_scored_one_kept():
    tr = HandTracker()
    d1, d2 = _det((200, 200), score=0.95), _det((201.0, 200.5), score=0.6)
    far = _det((500, 200))
    out = tr.update([d2, d1, far])
    assert len(out) == 2 and tr.duplicates_dropped == 1
    assert any(o.detection is d1 for o in out) and not any(o.detection is d2 for o in out)


def test_a_track_survives_max_missed_frames_then_ends():
    cfg = TrackerConfig(max_missed=3)
    tr = HandTracker(cfg)
    for t in range(5):
        tr.update([_det((100 + 5 * t, 100))], t)
    for t in range(5, 8):  # 3 frames lost
        assert tr.update([], t) == []
    out = tr.update([_det((100 + 5 * 8, 100))], 8)  # predicted with the (damped) velocity: matched
    assert out[0].track_id == 0 and not out[0].new
    for t in range(9, 13):  # 4 frames lost: more than max_missed
        tr.update([], t)
    assert tr.tracks == [] and len(tr.ended) == 1
    out = tr.update([_det((100 + 5 * 13, 100))], 13)
    assert out[0].track_id == 1 and out[0].new


def test_a_far_detection_starts_a_new_track_instead_of_stealing_one():
    tr = HandTracker()
    tr.update([_det((100, 100))], 0)
    out = tr.update([_det((400, 100))], 1)
    assert out[0].track_id == 1 and out[0].new


def test_keypoint_cost_is_the_median_distance_over_the_hand_size():
    a = _BASE.copy()
    b = a + [3.0, 4.0]
    assert keypoint_cost(a, b) == pytest.approx(5.0 / np.ptp(a, 0).max())
    assert keypoint_cost(a, b, size=50) == pytest.approx(0.1)


def test_bad_settings_and_frame_order_are_errors():
    with pytest.raises(ValueError, match="max_cost"):
        TrackerConfig(max_cost=0)
    with pytest.raises(ValueError, match="max_missed"):
        TrackerConfig(max_missed=-1)
    with pytest.raises(ValueError, match="velocity_decay"):
        TrackerConfig(velocity_decay=2.0)
    tr = HandTracker()
    tr.update([], 5)
    with pytest.raises(ValueError, match="increase"):
        tr.update([], 5)
