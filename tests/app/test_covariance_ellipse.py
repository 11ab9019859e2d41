"""The console's covariance ellipse of the tracking filter (app.console.layers.ellipse_segments)."""

from __future__ import annotations

import numpy as np
import pytest

from app.console.layers import ellipse_segments


def test_the_ellipse_has_the_covariance_axes_scaled_by_sigmas():
    # sigma_x = 0.2 m, sigma_y = 0.1 m, rotated by 30 degrees.
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    rotation = np.array([[c, -s], [s, c]])
    covariance = rotation @ np.diag([0.04, 0.01]) @ rotation.T
    nested = ((covariance[0, 0], covariance[0, 1]), (covariance[1, 0], covariance[1, 1]))
    segments = ellipse_segments((1.0, 2.0), nested, 2.0, 0.05, n=64)
    assert segments.shape == (64, 2, 3) and np.allclose(segments[:, :, 2], 0.05)
    points = segments[:, 0, :2] - (1.0, 2.0)
    local = points @ rotation  # into the ellipse's own axes
    assert np.allclose((local[:, 0] / 0.4) ** 2 + (local[:, 1] / 0.2) ** 2, 1.0, atol=1e-5)
    assert np.abs(local[:, 0]).max() == pytest.approx(0.4, rel=1e-3)
