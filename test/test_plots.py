"""PNG figures of runs: written, valid, skipped when their topics are absent; decimation."""

from __future__ import annotations

from bag_synth import write_synthetic_bag
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.image import imread
import numpy as np
import pytest

from crane_ros.analysis.plots import decimate, FIGURES, plot_runs
from crane_ros.bag.reader import read_bag
from crane_ros.contract import names


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp('plots')
    write_synthetic_bag(d / 'a', 1.0)
    write_synthetic_bag(d / 'b', 1.0, zeta=0.3, disturbance=0.2)
    return {'a': read_bag(d / 'a'), 'b': read_bag(d / 'b')}


@pytest.mark.slow
def test_single_run_figures(runs, tmp_path):
    paths = plot_runs({'a': runs['a']}, tmp_path / 'p')
    # run a has no disturbance messages: that figure is skipped
    assert [p.stem for p in paths] == [f for f in FIGURES if f != 'disturbance']
    for p in paths:
        img = imread(p)
        assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 800
        assert img[..., :3].std() > 0.01  # not blank


@pytest.mark.slow
def test_overlay_figures(runs, tmp_path):
    paths = plot_runs(runs, tmp_path, prefix='cmp_')
    assert [p.name for p in paths] == [f'cmp_{f}.png' for f in FIGURES]


@pytest.mark.slow
def test_figure_subset_and_missing_topics(runs, tmp_path):
    data = runs['a']
    only_states = type(data)(data.path, {names.TOPIC_JOINT_STATES:
                                         data[names.TOPIC_JOINT_STATES]}, data.t0_ns, {})
    assert [p.stem for p in plot_runs({'x': only_states}, tmp_path)] == ['states', 'inputs']
    assert plot_runs({'x': only_states}, tmp_path / 'n', figures=['norms', 'phase']) == []


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 20000), st.integers(10, 500))
def test_decimate_keeps_extremes(n, max_points):
    rng = np.random.default_rng(n)
    t = np.arange(n, dtype=float)
    y = rng.normal(size=n)
    tt, yy = decimate(t, y, max_points)
    assert len(tt) <= max(n, max_points + max_points // 2 + n // max(1, max_points // 2))
    assert yy.max() == y.max() and yy.min() == y.min()
    assert np.all(np.diff(tt) >= 0)
    assert set(tt.tolist()) <= set(t.tolist())
