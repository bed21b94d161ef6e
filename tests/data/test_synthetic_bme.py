import numpy as np
import pytest

from manidp import spd
from manidp.data import BMEDemos, SyntheticBMEConfig, load_bme_npz, save_bme_npz, synthesize_bme_demos
from manidp.errors import FileFormatError, ShapeError


def _condition(x: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvalsh(x)
    return ev[..., -1] / ev[..., 0]


def test_shapes_spd_and_determinism():
    a = synthesize_bme_demos(SyntheticBMEConfig(n_demos=4, n_steps=30, seed=3))
    b = synthesize_bme_demos(SyntheticBMEConfig(n_demos=4, n_steps=30, seed=3))
    c = synthesize_bme_demos(SyntheticBMEConfig(n_demos=4, n_steps=30, seed=4))
    assert a.t.shape == (4, 30) and a.X.shape == (4, 30, 3, 3) and a.q.shape == (4, 30, 6)
    assert np.allclose(a.t[0, 1] - a.t[0, 0], 0.1)
    assert bool(spd.is_spd(a.X).all())
    assert np.array_equal(a.X, b.X)
    assert not np.allclose(a.X, c.X)


def test_scenarios_differ_as_documented():
    turning = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning"))
    gentle = synthesize_bme_demos(SyntheticBMEConfig(scenario="gentle"))
    assert _condition(turning.X).max() > 80
    assert _condition(gentle.X).max() < 30
    # the major axis of the turning profile rotates a lot over the demonstration
    axis = np.linalg.eigh(turning.X[0])[1][..., -1]
    assert abs(axis[0] @ axis[-1]) < 0.9


def test_demonstrations_vary_but_stay_close():
    demos = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning"))
    d = spd.distance(demos.X[0], demos.X[1]).numpy()
    assert 0.01 < d.mean() < 1.0


def test_npz_round_trip(tmp_path):
    demos = synthesize_bme_demos(SyntheticBMEConfig(n_demos=2, n_steps=10))
    path = save_bme_npz(tmp_path / "d.npz", demos)
    loaded = load_bme_npz(path)
    assert np.array_equal(loaded.X, demos.X) and np.array_equal(loaded.q, demos.q)
    assert loaded.meta["scenario"] == "turning"


def test_flat_samples_are_one_demonstration(tmp_path):
    demos = synthesize_bme_demos(SyntheticBMEConfig(n_demos=2, n_steps=10))
    t, x = demos.flat()
    np.savez(tmp_path / "flat.npz", t=t, X=x)
    loaded = load_bme_npz(tmp_path / "flat.npz")
    assert loaded.t.shape == (1, 20)


def test_bad_files(tmp_path):
    np.savez(tmp_path / "no_x.npz", t=np.zeros(3))
    with pytest.raises(FileFormatError, match=r"lacks the key\(s\) \['X'\]"):
        load_bme_npz(tmp_path / "no_x.npz")
    with pytest.raises(FileFormatError, match="no demonstration file"):
        load_bme_npz(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="not a readable"):
        load_bme_npz(tmp_path / "junk.npz")
    np.savez(tmp_path / "obj.npz", t=np.array([object()], dtype=object), X=np.zeros((1, 2, 2)))
    with pytest.raises(FileFormatError):
        load_bme_npz(tmp_path / "obj.npz")
    with pytest.raises(ShapeError, match="matching t"):
        BMEDemos(t=np.zeros((2, 3)), X=np.zeros((2, 4, 3, 3)))


def test_config_is_checked():
    with pytest.raises(ValueError, match="scenario must be one of"):
        SyntheticBMEConfig(scenario="wobbly")
