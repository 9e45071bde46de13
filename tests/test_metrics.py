import numpy as np
import pytest
import torch

from mov3d.errors import ParameterError
from mov3d.metrics.voxel import voxel_iou


def _hand_case():
    """Target {A, B, C}; predicted A 0.9, B 0.35, D 0.5, everything else 0."""
    pred = np.zeros((4, 4, 4))
    target = np.zeros((4, 4, 4), bool)
    a, b, c, d = (0, 0, 0), (1, 2, 3), (3, 3, 3), (2, 0, 1)
    for v in (a, b, c):
        target[v] = True
    pred[a], pred[b], pred[d] = 0.9, 0.35, 0.5
    # t=0.3: pred {A,B,D}: |∩|=2 (A,B), |∪|=4 (A,B,C,D) -> 0.5
    # t=0.4: pred {A,D}: |∩|=1, |∪|=4 -> 0.25
    # t=0.6: pred {A}: |∩|=1, |∪|=3 -> 1/3
    return pred, target, [0.5, 0.25, 1 / 3]


def test_hand_worked_iou():
    pred, target, expected = _hand_case()
    got = voxel_iou(pred, target, [0.3, 0.4, 0.6])
    assert got.shape == (1, 3)
    assert np.allclose(got[0], expected)


def test_batches_and_empty_grids():
    pred, target, expected = _hand_case()
    empty = np.zeros_like(pred)
    batch_p = np.stack([pred, empty, empty])
    batch_t = np.stack([target, np.zeros_like(target), target])
    got = voxel_iou(batch_p, batch_t, (0.3, 0.4))
    # both empty -> 1 by convention; nothing predicted for a non-empty target -> 0
    assert np.allclose(got, [[0.5, 0.25], [1.0, 1.0], [0.0, 0.0]])


def test_torch_matches_numpy(rng):
    p = rng.random((5, 8, 8, 8))
    t = rng.random((5, 8, 8, 8)) < 0.3
    got = voxel_iou(torch.from_numpy(p), torch.from_numpy(t), [0.3, 0.4, 0.5])
    assert isinstance(got, torch.Tensor) and got.shape == (5, 3)
    assert np.allclose(got.numpy(), voxel_iou(p, t, [0.3, 0.4, 0.5]), atol=1e-6)
    pred, target, expected = _hand_case()
    assert np.allclose(voxel_iou(torch.tensor(pred), torch.tensor(target), [0.3, 0.4, 0.6]).numpy(), [expected])


def test_bad_input():
    with pytest.raises(ParameterError):
        voxel_iou(np.zeros((2, 4, 4, 4)), np.zeros((2, 4, 4, 5)))
    with pytest.raises(ParameterError):
        voxel_iou(np.zeros((4, 4, 4)), np.zeros((4, 4, 4)), 1.5)
    with pytest.raises(ParameterError):
        voxel_iou(np.zeros((4, 4)), np.zeros((4, 4)))
