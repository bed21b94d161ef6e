import numpy as np
import pytest

from manidp.errors import ShapeError
from manidp.spd.checks import is_spd
from manidp.viz.bme_profile import plot_bme_profile
from manidp.viz.cone_section import BLOCKS, plot_cone_sections, section_coordinates
from manidp.viz.final_bme import plot_final_vs_desired
from manidp.viz.scale_sweep import plot_scale_sweep
from tests.conftest import random_spd, random_symmetric


def test_cone_section_disk_is_the_spd_cone():
    """A 2x2 block with positive trace is SPD exactly when its unit-trace point lies in the unit disk."""
    x = random_symmetric(400, d=3, seed=5).numpy() + 1.5 * np.eye(3)
    for block in BLOCKS:
        sub = x[:, list(block)][:, :, list(block)]
        p = section_coordinates(x, block)
        trace_ok = np.trace(sub, axis1=1, axis2=2) > 0
        inside = (p**2).sum(-1) < 1
        assert np.array_equal(inside[trace_ok], is_spd(sub).numpy()[trace_ok])
        assert np.isnan(p[~trace_ok]).all()
    # a multiple of the identity is the disk's centre; scaling does not move a point
    assert np.allclose(section_coordinates(2.5 * np.eye(3), (0, 2)), 0.0)
    assert np.allclose(section_coordinates(3 * x[:5], (0, 1)), section_coordinates(x[:5], (0, 1)))


def test_figures_write_small_pngs(tmp_path):
    demos = random_spd(3, 20, seed=2).numpy()
    t = np.arange(20) * 0.1
    profiles = {"SPD-GMR": demos[0], "GMM-GMR": demos[1]}
    paths = [
        plot_bme_profile(
            [t] * 3, list(demos), t, profiles, tmp_path / "p.png", centres=(t[[2, 9]], demos[0, [2, 9]])
        ),
        plot_cone_sections(demos, profiles, tmp_path / "c.png"),
        plot_final_vs_desired(
            {"DP": {"final": demos[0], "desired": demos[1], "d2": np.ones(20), "success": [True] * 20}},
            tmp_path / "f.png",
        ),
        plot_scale_sweep(
            [0, 0.5, 1], [0.5, 0.7, 0.6], [[0.4, 0.6], [0.6, 0.8], [0.5, 0.7]], tmp_path / "s.png"
        ),
    ]
    for p in paths:
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size < 200_000


def test_figures_refuse_bad_shapes(tmp_path):
    demos = random_spd(2, 10, seed=3).numpy()
    with pytest.raises(ShapeError, match="d2"):
        plot_final_vs_desired(
            {"DP": {"final": demos[0], "desired": demos[1], "d2": np.ones(3)}}, tmp_path / "f.png"
        )
    with pytest.raises(ShapeError, match="final and desired"):
        plot_final_vs_desired(
            {"DP": {"final": demos[0], "desired": demos[1, :4], "d2": np.ones(10)}}, tmp_path / "f.png"
        )
    with pytest.raises(ShapeError, match="ci95"):
        plot_scale_sweep([0, 1], [0.5, 0.6], [[0.4, 0.6]], tmp_path / "s.png")
    with pytest.raises(ShapeError, match="demonstration 1"):
        plot_bme_profile(
            [np.arange(10), np.arange(10)], [demos[0], demos[1, :, :2]], np.arange(10), {}, tmp_path / "p.png"
        )
