"""Up vectors along camera paths (`vpq_jax._path._orient`): parallel transport of the up vector
between consecutive viewing directions.

Reference values are closed forms: a rotation by 90 degrees about z carries +y to -x, and
so on; a rotation about an axis leaves that axis where it is.
"""

import numpy as np
import pytest

from vpq_jax._path._orient import up_vectors

# Issue 14: `vpq smooth` on this path failed with "up must be a finite non-zero vector,
# got [nan, nan, nan]": frame 0's up (+y) is frame 1's viewing direction (-y), and
# projecting it onto frame 1's image plane divides by zero.
SPARSE = np.array([[3.0, 0, 0], [0, 3, 0], [-3, 0, 0], [0, -3, 0], [0, 0, 3]])


def _check_frames(up: np.ndarray, eyes: np.ndarray) -> None:
    fwd = -eyes / np.linalg.norm(eyes, axis=1, keepdims=True)
    assert np.all(np.isfinite(up))
    np.testing.assert_allclose(np.linalg.norm(up, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", up, fwd), 0.0, atol=1e-12)


def test_sparse_path_where_up_becomes_the_viewing_direction():
    up = up_vectors(SPARSE, np.zeros((5, 3)), closed=False)
    _check_frames(up, SPARSE)
    # the viewing direction turns by 90 degrees about +z three times (up: +y -> -x -> -y
    # -> +x), then about -x, which carries +x to itself
    expected = [[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0], [1, 0, 0]]
    np.testing.assert_allclose(up, expected, atol=1e-12)
    closed = up_vectors(SPARSE, np.zeros((5, 3)), closed=True)
    _check_frames(closed, SPARSE)
    np.testing.assert_allclose(closed[0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("eps", [1e-7, 1e-4])
def test_up_vectors_are_continuous_near_that_case(eps):
    # moving frame 1 by eps around the degenerate configuration moves every up vector by
    # O(eps); a projection flipped it between -x and +x with the sign of eps
    ups = []
    for sign in (1.0, -1.0):
        eyes = SPARSE.copy()
        eyes[1, 0] = sign * eps
        ups.append(up_vectors(eyes, np.zeros((5, 3)), closed=False))
        _check_frames(ups[-1], eyes)
    assert np.abs(ups[0] - ups[1]).max() < 10 * eps


def test_transport_closed_forms():
    from vpq_jax._path._orient import transport

    x, y, z = np.eye(3)
    np.testing.assert_allclose(transport(y, -x, -y), -x, atol=1e-15)  # 90 degrees about +z
    np.testing.assert_allclose(transport(x, y, -z), x, atol=1e-15)  # about -x: x stays
    np.testing.assert_allclose(transport(y, x, -x), y, atol=1e-15)  # a half turn about y
    np.testing.assert_allclose(transport(y, x, x), y, atol=1e-15)  # no turn
    c, s = np.cos(0.3), np.sin(0.3)  # 0.3 rad about z: y -> (-s, c, 0)
    np.testing.assert_allclose(transport(y, x, np.array([c, s, 0.0])), [-s, c, 0], atol=1e-15)
