"""Training data of docs/biped.md#training-data: zero-phase low-pass, decimation, and the on-disk cache."""
import numpy as np
import pytest
import torch

import biped.data as data
from biped.body import BodyParams
from biped.data import lowpass_taps, walking_data, zero_phase_lowpass
from biped.task import biped_shape, biped_task

TINY = dict(seconds=0.05, train_u0=(4.0, 5.0), test_u0=(6.0,))


def test_zero_phase_filter_does_not_shift_a_slow_sine():
    rate = 10_000.0
    t = np.arange(0, 3.0, 1 / rate)
    slow = np.sin(2 * np.pi * 1.5 * t)[:, None, None] * np.ones((1, 2, 3))
    filtered = zero_phase_lowpass(slow, lowpass_taps(401, 40.0, rate))
    assert filtered.shape == slow.shape
    assert np.abs(filtered - slow).max() < 1e-3                      # no delay, no gain change, good ends
    lags = np.arange(-50, 51)
    correlation = [np.dot(np.roll(filtered[:, 0, 0], lag)[100:-100], slow[100:-100, 0, 0]) for lag in lags]
    assert lags[int(np.argmax(correlation))] == 0


def test_filter_removes_what_would_alias():
    rate = 10_000.0
    t = np.arange(0, 1.0, 1 / rate)
    fast = np.sin(2 * np.pi * 200 * t)[:, None]
    assert np.abs(zero_phase_lowpass(fast, lowpass_taps(401, 40.0, rate))[500:-500]).max() < 1e-2


def test_data_layout_and_cache_hit(tmp_path, monkeypatch):
    calls = []
    original = data.simulate_walkers

    def counting(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(data, "simulate_walkers", counting)
    first = walking_data(**TINY, cache_dir=tmp_path)
    assert calls[0]["record_hz"] == 10_000.0 and len(calls) == 1
    assert first.train_angles.shape == (5, 2, 4) and first.test_angles.shape == (5, 1, 4)
    assert first.train_angles.dtype == torch.float64 and first.sample_hz == 100.0 and first.seconds == 0.05
    assert first.train_u0.tolist() == [4.0, 5.0] and first.test_u0.tolist() == [6.0]
    assert first.train_angles[0, 0].tolist() == pytest.approx([1.4137, 1.7907, 1.4137, 1.7907], abs=2e-3)
    second = walking_data(**TINY, cache_dir=tmp_path)
    assert len(calls) == 1 and torch.equal(first.train_angles, second.train_angles)
    assert torch.equal(first.test_angles, second.test_angles)
    assert [p.suffix for p in tmp_path.iterdir()] == [".npz"]           # no temporary left behind


def test_a_changed_parameter_is_never_served_from_cache(tmp_path, monkeypatch):
    calls = []
    original = data.simulate_walkers
    monkeypatch.setattr(data, "simulate_walkers", lambda *a, **k: calls.append(k) or original(*a, **k))
    walking_data(**TINY, cache_dir=tmp_path)
    changes = [dict(cutoff_hz=30.0), dict(taps=201), dict(body=BodyParams(kg=12000.0)),
               dict(seconds=0.06), dict(train_u0=(4.0, 5.1)), dict(targets="compensated")]
    for n, change in enumerate(changes, start=2):
        walking_data(**{**TINY, **change}, cache_dir=tmp_path)
        assert len(calls) == n, change
    assert len(list(tmp_path.iterdir())) == len(changes) + 1


def test_cache_folder_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("LEAKYRNN_CACHE", str(tmp_path / "env"))
    walking_data(**TINY)
    assert len(list((tmp_path / "env").glob("*.npz"))) == 1


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(ValueError, match="cutoff_hz"):
        walking_data(**TINY, cutoff_hz=50.0, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="taps"):
        walking_data(**TINY, taps=400, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="sample_hz"):
        walking_data(**TINY, sample_hz=300.0, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="u0"):
        walking_data(**{**TINY, "test_u0": (float("nan"),)}, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="integrator"):
        walking_data(**TINY, integrator="heun", cache_dir=tmp_path)
    with pytest.raises(ValueError, match="targets must be one of angles, compensated"):
        walking_data(**TINY, targets="torques", cache_dir=tmp_path)


@pytest.mark.parametrize("seconds, sample_hz", [(0.05, 100.0), (0.0553, 100.0), (0.05, 200.0)])
def test_biped_shape_is_the_shape_of_the_task(seconds, sample_hz, tmp_path):
    """train.py sizes a run by ``biped_shape`` before any walk is simulated: it must be what the task holds."""
    task = biped_task(seconds, sample_hz=sample_hz, cache_dir=tmp_path)
    assert task.shape == biped_shape(seconds, sample_hz=sample_hz)
    assert (task.shape.n_input, task.shape.n_output, task.shape.patterns) == (2, 4, 16)


@pytest.mark.parametrize("spoil, problem", [
    (lambda path: path.write_bytes(path.read_bytes()[:100]), "is unreadable (BadZipFile)"),
    (lambda path: path.write_bytes(b""), "is unreadable (EOFError)"),
    (lambda path: np.savez(path.open("wb"), other=np.zeros(3)), "is unreadable (KeyError)"),
    (lambda path: np.savez(path.open("wb"), angles=np.zeros((2, 3, 4))),
     "holds float64 angles of shape (2, 3, 4), not float64 of shape (5, 3, 4)"),
    (lambda path: np.savez(path.open("wb"), angles=np.zeros((5, 3, 4), dtype=np.int64)),
     "holds int64 angles of shape (5, 3, 4), not float64 of shape (5, 3, 4)"),
    (lambda path: np.savez(path.open("wb"), angles=np.full((5, 3, 4), np.nan)),
     "holds 60 angles that are NaN or infinite"),
])
def test_a_bad_cache_file_is_named_and_recorded_again(tmp_path, capsys, spoil, problem):
    good = walking_data(**TINY, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.npz")
    spoil(path)
    again = walking_data(**TINY, cache_dir=tmp_path)
    assert capsys.readouterr().err == f"biped.data: the data cache {path} {problem}; recording the data again\n"
    assert torch.equal(again.train_angles, good.train_angles) and torch.equal(again.test_angles, good.test_angles)
    walking_data(**TINY, cache_dir=tmp_path)  # the file was replaced: read silently now
    assert capsys.readouterr().err == ""


def test_an_empty_cache_variable_means_the_default_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("LEAKYRNN_CACHE", "")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert data.default_cache_dir() == tmp_path / ".cache" / "leakyrnn"
