"""Training and test data of chapter 4 (docs/biped.md#training-data): CPG-walked limb angles, filtered and decimated.

θ1..θ4 are recorded at the simulation rate (10 kHz at dt = 1e-4 s) for the 8 training and 8 test u0
values in one batched run, low-passed with a 401-tap linear-phase FIR from ``scipy.signal.firwin``
applied with its 200-sample delay compensated (so zero-phase: the angles are not delayed), and every
100th sample is kept (100 Hz). The default cutoff, 40 Hz = 0.8 × the new Nyquist rate (MATLAB's
``decimate`` convention), keeps the gait's harmonics (99 % of the signal lies below 5 Hz; the FIR
passes 10 Hz at 0.97) while attenuating what would alias (60 Hz at 0.13, 80 Hz and up below 0.006).
Results are cached on disk, keyed by a hash of everything that shaped them, so a second call is
instant and a changed parameter never serves stale data.
"""
import dataclasses
import hashlib
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from leakyrnn.checkpoint import atomic_writer

from .body import BodyParams
from .cpg import CPGParams
from .integrators import check_dt, check_integrator
from .simulate import simulate_walkers

TRAIN_U0 = (4.0, 4.3, 4.7, 5.0, 5.3, 5.7, 6.0, 6.3)
TEST_U0 = (4.15, 4.5, 4.85, 5.15, 5.5, 5.85, 6.15, 6.45)
TARGETS = ("angles", "compensated")  # the CPG's angles (§4.2), or the PD-compensated reference (biped.compensation)
FORMAT_VERSION = 1  # part of the cache key: bump it whenever the simulation or filtering code changes


@dataclass
class WalkingData:
    """Decimated joint angles: ``*_angles`` (T, B, 4) float64, time-major, θ1..θ4 per walker;
    ``*_u0`` (B,); sample k is at k / sample_hz seconds from the standing start."""

    train_u0: torch.Tensor
    train_angles: torch.Tensor
    test_u0: torch.Tensor
    test_angles: torch.Tensor
    sample_hz: float
    seconds: float


def lowpass_taps(taps: int, cutoff_hz: float, sample_hz: float) -> np.ndarray:
    """A symmetric (type I) FIR low-pass from ``scipy.signal.firwin`` (Hamming window)."""
    if taps < 3 or taps % 2 == 0:
        raise ValueError(f"taps must be an odd number >= 3 (a symmetric FIR with integer delay), got {taps}")
    if not 0 < cutoff_hz < sample_hz / 2:
        raise ValueError(f"cutoff_hz must lie in (0, {sample_hz / 2}) Hz, got {cutoff_hz}")
    import scipy.signal  # here, not at import: it costs seconds of every command's start-up

    return scipy.signal.firwin(taps, cutoff_hz, fs=sample_hz)


def zero_phase_lowpass(signal: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """Filter ``signal`` along axis 0 with symmetric ``taps``, delay compensated (zero phase).

    The ends are extended by odd reflection (as ``scipy.signal.filtfilt`` pads) so the filter
    sees no jump; a 'valid' convolution of the padded signal then lines up with the original.
    """
    half = (len(taps) - 1) // 2
    if signal.shape[0] <= half:
        raise ValueError(f"signal of {signal.shape[0]} samples is too short for a {len(taps)}-tap filter")
    head = 2 * signal[:1] - signal[half:0:-1]
    tail = 2 * signal[-1:] - signal[-2:-half - 2:-1]
    padded = np.concatenate([head, signal, tail], axis=0)
    kernel = taps.reshape((-1,) + (1,) * (signal.ndim - 1))
    import scipy.signal

    return scipy.signal.fftconvolve(padded, kernel, mode="valid", axes=0)


def default_cache_dir() -> Path:
    """$LEAKYRNN_CACHE if set and not empty, else ~/.cache/leakyrnn."""
    return Path(os.environ.get("LEAKYRNN_CACHE", "").strip() or Path.home() / ".cache" / "leakyrnn")


def check_cache_folder(folder: Path) -> None:
    """Make sure ``folder`` is (or can be made) a writable folder, before minutes of simulating."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ValueError(f"the data cache {folder} (LEAKYRNN_CACHE) is not a folder: it, or a folder "
                         f"above it, is a file") from None
    except OSError as error:
        raise ValueError(f"cannot create the data cache {folder} (LEAKYRNN_CACHE): {error.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write the data cache {folder} (LEAKYRNN_CACHE): permission denied")


def walking_data(seconds: float = 10.0, train_u0: Sequence[float] = TRAIN_U0, test_u0: Sequence[float] = TEST_U0,
                 dt: float = 1e-4, integrator: str = "rk4", taps: int = 401, cutoff_hz: float = 40.0,
                 sample_hz: float = 100.0, body: BodyParams = BodyParams(), cpg: CPGParams = CPGParams(),
                 cache_dir: Optional[Union[str, Path]] = None,
                 progress: Optional[Callable[[int, int], None]] = None, targets: str = "angles") -> WalkingData:
    """The docs/biped.md#training-data data set: walk all u0 in one batch, filter, decimate to ``sample_hz``; cached.

    ``targets="compensated"``: θ + e instead of the angles θ, the reference whose segment-law PD torques equal
    the CPG's segment moments along its walk (``biped.compensation``, docs/pd_laws.md#compensated-targets).
    """
    if targets not in TARGETS:
        raise ValueError(f"targets must be one of {', '.join(TARGETS)}, got {targets!r}")
    dt = check_dt(dt)
    check_integrator(integrator)
    step_hz = 1.0 / dt
    factor = round(step_hz / sample_hz)
    if not sample_hz > 0 or factor < 1 or abs(factor * sample_hz - step_hz) > 1e-6 * step_hz:
        raise ValueError(f"sample_hz = {sample_hz} must divide the step rate 1/dt = {step_hz}")
    if not 0 < cutoff_hz < sample_hz / 2:
        raise ValueError(f"cutoff_hz = {cutoff_hz} must lie in (0, {sample_hz / 2}) Hz, below the new Nyquist rate")
    filter_taps = lowpass_taps(taps, cutoff_hz, step_hz)
    train, test = [float(u) for u in train_u0], [float(u) for u in test_u0]
    if not train or not test:
        raise ValueError("train_u0 and test_u0 must each hold at least one value")
    key = {"format": FORMAT_VERSION, "seconds": float(seconds), "train_u0": train, "test_u0": test, "dt": dt,
           "integrator": integrator, "taps": taps, "cutoff_hz": float(cutoff_hz), "window": "hamming",
           "sample_hz": float(sample_hz), "body": dataclasses.asdict(body), "cpg": dataclasses.asdict(cpg)}
    if targets != "angles":  # the angles' key stays as it was, so their cached files stay valid
        key["targets"] = targets
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"biped_walking_{digest}.npz"
    samples = math.ceil(round(float(seconds) / dt) / factor)  # count_steps' steps, every factor-th kept
    arrays = _cached(path, (samples, len(train) + len(test), 4)) if path.exists() else None
    if arrays is None:
        check_cache_folder(path.parent)
        arrays = _record(train, test, seconds, dt, integrator, step_hz, filter_taps, factor, body, cpg, progress,
                         targets)
        with atomic_writer(path) as file:
            np.savez(file, **arrays)
    n_train = len(train)
    return WalkingData(train_u0=torch.tensor(train, dtype=torch.float64),
                       train_angles=torch.from_numpy(arrays["angles"][:, :n_train].copy()),
                       test_u0=torch.tensor(test, dtype=torch.float64),
                       test_angles=torch.from_numpy(arrays["angles"][:, n_train:].copy()),
                       sample_hz=float(sample_hz), seconds=float(seconds))


def _cached(path: Path, shape: tuple) -> Optional[dict]:
    """The arrays of the cache file ``path``, checked to be what :func:`_record` stores (float64
    angles of ``shape``, all finite); None, after a line on stderr naming the file and what is wrong
    with it, where they are not: the caller records the data again and replaces the file."""
    try:
        with np.load(path, allow_pickle=False) as stored:
            angles = stored["angles"]
        if angles.dtype != np.float64 or angles.shape != shape:
            problem = f"holds {angles.dtype} angles of shape {angles.shape}, not float64 of shape {shape}"
        elif not np.isfinite(angles).all():
            problem = f"holds {np.count_nonzero(~np.isfinite(angles))} angles that are NaN or infinite"
        else:
            return {"angles": angles}
    except Exception as error:  # numpy raises many types for a cut, empty or foreign file
        problem = f"is unreadable ({type(error).__name__})"
    print(f"biped.data: the data cache {path} {problem}; recording the data again", file=sys.stderr)
    return None


def _record(train, test, seconds, dt, integrator, step_hz, filter_taps, factor, body, cpg, progress,
            targets) -> dict:
    """One batched walk at the step rate, its angles (or compensated targets) filtered and decimated:
    {"angles": (T, B, 4)}."""
    recorder = None
    if targets == "compensated":
        from .compensation import MomentRecorder
        recorder = MomentRecorder(body, cpg)
    walk = simulate_walkers(train + test, seconds, dt=dt, integrator=integrator, record_hz=step_hz,
                            body=body, cpg=cpg, progress=progress, observe=recorder)
    if walk.fell.any():
        fallen = [u for u, fell in zip(train + test, walk.fell.tolist()) if fell]
        warnings.warn(f"the CPG walker fell at u0 = {fallen}; its angles are not a walking pattern")
    reference = walk.angles
    if recorder is not None:
        from .control import KD, KP
        from .compensation import compensation
        reference = reference + compensation(recorder.pd_terms(), dt, KP, KD)[:reference.shape[0]]
    filtered = zero_phase_lowpass(reference.numpy(), filter_taps)
    return {"angles": np.ascontiguousarray(filtered[::factor])}
