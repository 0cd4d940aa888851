"""Running a compiled loop, its K networks split over threads.

:func:`~leakyrnn.kernels.switches.set_num_threads` (default 1) splits the K networks
of a batched call over that many threads, with the same results: numba's own threads
(``parallel=True``, OpenMP or TBB) where its threading layer is safe to enter from
several threads, else plain threads of ours (:class:`_Workers`).  GNU OpenMP does not
survive a ``fork``: a process that split its networks must not fork children that do
it again (torchrun's processes are not forks).
"""

from __future__ import annotations

import queue
import threading
import warnings

from .compiler import compiled_loops, parallel_loops
from . import epoch_loops, rnn_loops
from .switches import lock, state


class _Workers:
    """``count`` daemon threads running the shares they are handed (the calling thread takes one too).

    Plain threads and ``queue.SimpleQueue`` (a hand-over costs ~5 µs) rather than a
    ``ThreadPoolExecutor``, whose futures cost ~85 µs per round trip here — at K = 24
    figure-8 networks a tenth of a whole batched forward.
    """

    def __init__(self, count: int):
        self.count = count
        self.tasks = queue.SimpleQueue()
        for index in range(count):
            threading.Thread(target=self._serve, name=f"leakyrnn-kernels-{index}", daemon=True).start()

    def _serve(self) -> None:
        while (task := self.tasks.get()) is not None:
            function, args, replies = task
            try:
                function(*args)
                replies.put(None)
            except BaseException as error:  # handed to the caller, which raises it
                replies.put(error)

    def run(self, function, shares) -> None:
        """``function(*share)`` for every share, the first on this thread; raise what any raised."""
        replies = queue.SimpleQueue()
        for share in shares[1:]:
            self.tasks.put((function, share, replies))
        errors = []
        try:
            function(*shares[0])
        except BaseException as error:
            errors.append(error)
        errors += [error for error in (replies.get() for _ in shares[1:]) if error is not None]
        if errors:
            raise errors[0]

    def stop(self) -> None:
        for _ in range(self.count):
            self.tasks.put(None)


NETWORK_AXES = {**rnn_loops.NETWORK_AXES, **epoch_loops.NETWORK_AXES}
_workers: dict[int, _Workers] = {}  # at most one entry: threads → its workers


def _workers_for(threads: int) -> _Workers:
    if threads not in _workers:
        for old in _workers.values():
            old.stop()
        _workers.clear()
        _workers[threads] = _Workers(threads - 1)
    return _workers[threads]


def _networks(array, axis, first, last):
    if axis is None:
        return array
    return array[first:last] if axis == 0 else array[:, first:last]


def _call(function, name, args) -> None:
    """``function(*args)``, its K networks split over up to :func:`get_num_threads` threads.

    The split runs on numba's own threads (OpenMP or TBB; a hand-over costs a few µs)
    where its threading layer allows, else on :class:`_Workers`.
    """
    axes = NETWORK_AXES.get(name)
    count = args[0].shape[0]  # K: every batched loop takes the weights first
    threads = min(count, state["threads"]) if axes else 1
    if threads <= 1:
        function(*args)
        return
    parallel = parallel_loops() if state["numba_threads"] else None
    if parallel is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        parallel[name](*args)
        return
    bounds = [count * share // threads for share in range(threads + 1)]
    shares = [[_networks(arg, axis, bounds[t], bounds[t + 1]) for arg, axis in zip(args, axes)]
              for t in range(threads)]
    with lock:
        workers = _workers_for(threads)
    workers.run(function, shares)


def run(name, *args) -> bool:
    """Run compiled loop ``name``; False (and the kernels off for good) if numba fails to compile it."""
    compiled = compiled_loops()
    if compiled is None:
        return False
    try:
        _call(compiled[name], name, args)
    except Exception as error:
        from numba.core.errors import NumbaError

        if not isinstance(error, NumbaError):
            raise
        warnings.warn(f"leakyrnn: the compiled loops failed to build ({type(error).__name__}); "
                      "using the torch loops instead", RuntimeWarning, stacklevel=3)
        state["compiled"], state["import_failed"] = None, True
        return False
    return True


