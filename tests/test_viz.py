"""The numpy voxel views of reconstruct's report: which way is up, left and near."""

import numpy as np

from mov3d.viz import voxel_views

WHITE = 255


def _panels(occ):
    image = voxel_views(occ, size_px=8)  # one pixel per voxel
    n = occ.shape[0]
    return image[:, :n, 0], image[:, n:2 * n, 0], image[:, 2 * n:, 0]


def test_views_put_up_up_and_x_right():
    occ = np.zeros((8, 8, 8), bool)
    occ[6, 1, 7] = True  # large x, small y, top
    front, side, top = _panels(occ)
    assert front[0, 6] != WHITE and (front != WHITE).sum() == 1  # front: row 0 is the top, column = x
    assert side[0, 1] != WHITE and (side != WHITE).sum() == 1  # side (from +x): column = y
    assert top[8 - 1 - 1, 6] != WHITE and (top != WHITE).sum() == 1  # top (from +z): row from +y down, column = x


def test_nearer_is_brighter():
    occ = np.zeros((8, 8, 8), bool)
    occ[2, 0, 4] = True  # right in front of the front camera (y = 0)
    occ[5, 7, 4] = True  # at the back
    front, _, _ = _panels(occ)
    assert front[3, 2] > front[3, 5] > 0
