from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from llm_assist.core.path import Path


def l_path() -> Path:
    return Path([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])


def test_arc_length_and_headings() -> None:
    p = l_path()
    assert p.length == pytest.approx(20.0)
    np.testing.assert_allclose(p.s, [0, 10, 20])
    np.testing.assert_allclose(p.heading, [0, np.pi / 2, np.pi / 2])


def test_interpolate_clips_and_is_vectorised() -> None:
    out = l_path().interpolate(np.array([[-5.0, 5.0], [15.0, 50.0]]))
    assert out.shape == (2, 2, 3)
    np.testing.assert_allclose(out[0, 0], [0, 0, 0])
    np.testing.assert_allclose(out[1, 0, :2], [10, 5])
    np.testing.assert_allclose(out[1, 1, :2], [10, 10])


def test_project_and_frenet() -> None:
    p = l_path()
    pts = np.array([[5.0, 1.0], [11.0, 5.0], [-3.0, 0.0]])
    np.testing.assert_allclose(p.project(pts), [5.0, 15.0, 0.0])
    fr = p.frenet(pts[:2])
    np.testing.assert_allclose(fr, [[5.0, 1.0], [15.0, -1.0]])


def test_duplicates_dropped_and_unwrapped_heading() -> None:
    p = Path([[0.0, 0.0], [0.0, 0.0], [-1.0, 0.001], [-2.0, -0.001]])
    assert len(p) == 3
    assert np.all(np.abs(np.diff(p.heading)) < 0.1)  # no 2*pi jump across +-pi


def test_offset_and_substring() -> None:
    p = Path([[0.0, 0.0], [10.0, 0.0]])
    np.testing.assert_allclose(p.offset(2.0).xy, [[0, 2], [10, 2]])
    sub = p.substring(2.5, 7.0)
    assert sub.length == pytest.approx(4.5)
    np.testing.assert_allclose(sub.xy[0], [2.5, 0.0])


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        Path(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="finite"):
        Path([[0.0, 0.0], [np.nan, 1.0]])


@given(st.lists(st.floats(0, 30), min_size=1, max_size=20))
def test_from_frenet_round_trip(svals: list[float]) -> None:
    circle = np.stack([20 * np.cos(np.linspace(0, 2, 60)), 20 * np.sin(np.linspace(0, 2, 60))], 1)
    p = Path(circle)
    s = np.array(svals)
    poses = p.from_frenet(s, np.full(len(s), 0.5))
    fr = p.frenet(poses[:, :2])
    np.testing.assert_allclose(fr[:, 1], 0.5, atol=0.02)
    np.testing.assert_allclose(fr[:, 0], np.clip(s, 0, p.length), atol=0.1)
