"""SURF's fast-Hessian keypoint detector (Bay et al. 2008), on scikit-image.

The paper counted SURF keypoints; only their locations were used. SURF is absent from
OpenCV's wheels, but its detector is the determinant of the Hessian computed with box
filters on an integral image, which ``skimage.feature.hessian_matrix_det`` provides
(the ``hessian`` extra: ``pip install 'diva-rl[hessian]'``). As in SURF:

* the box filters of the first two octaves, 9, 15, 21, 27, 39 and 51 pixels wide;
* a keypoint where the determinant is the largest of its 3 x 3 x 3 neighbourhood in
  position and scale, at an inner scale, above ``threshold``, and where the filter lies
  inside the image;
* the threshold in the unit of OpenCV's ``hessianThreshold`` (responses of 8-bit
  intensities normalised by the filter area; OpenCV's default is 100).

Unlike SURF, keypoints keep the pixel they were found at (no sub-pixel fit) and every
scale is computed at full resolution: the features count keypoints per 4-pixel block.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

FILTER_SIZES = (9, 15, 21, 27, 39, 51)
DEFAULT_THRESHOLD = 100


def hessian_determinants(image: np.ndarray) -> np.ndarray:
    """float32 (len(FILTER_SIZES), rows, columns): the box-filter Hessian determinant of a
    uint8 image at each filter size, in OpenCV's unit (8-bit intensities)."""
    try:
        from skimage.feature import hessian_matrix_det
    except ImportError:
        raise ImportError("the hessian detector needs scikit-image: pip install 'diva-rl[hessian]'") from None
    scaled = np.asarray(image, dtype=np.float32) / np.float32(255)
    # scikit-image's box filters are int(3 * sigma) wide
    dets = np.stack([hessian_matrix_det(scaled, sigma=size / 3) for size in FILTER_SIZES])
    return dets * np.float32(255**2)


def fast_hessian_keypoints(image: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """Keypoint positions of a uint8 (rows, columns) image: float64 (K, 2), (column, row)."""
    dets = hessian_determinants(image)
    peaks = dets == maximum_filter(dets, size=3, mode="constant", cval=-np.inf)
    peaks &= dets > threshold
    peaks[0] = peaks[-1] = False  # the first and last scales have no neighbour above or below
    for layer, size in zip(peaks, FILTER_SIZES, strict=True):  # as SURF: the filter inside the image
        border = size // 2 + 1
        layer[:border] = layer[-border:] = False
        layer[:, :border] = layer[:, -border:] = False
    _, rows, cols = np.nonzero(peaks)
    return np.column_stack([cols, rows]).astype(np.float64)
