"""The local engine: a pool of worker processes on this machine (no set-up).

Each worker is a spawned process (safe on every platform, no state inherited from the
driver) that receives the plan once, then batches, and sends every row back as soon as the
run is done. The driver knows which run each worker is in, so:

* a worker that dies (killed, out of memory, a crash in a native library) loses only the
  run it was in: that run and the rest of its batch are queued again and a new worker is
  started; a run in which workers died twice is a ``worker-died`` row, so one run that
  crashes its worker cannot stop the sweep;
* a run that exceeds the sweep's timeout by :data:`HARD_TIMEOUT_GRACE` (a step stuck in a
  solver, which the run's own timeout check between steps cannot see) has its worker killed
  and is a ``timeout`` row;
* Ctrl-C stops the workers at once (they ignore SIGINT; the driver kills them): the rows
  already received are kept, the runs in progress are redone by ``--resume``.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import suppress
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

from ccmc.errors import CcmcError
from ccmc.sweep.plan import Plan
from ccmc.sweep.run import error_row

HARD_TIMEOUT_GRACE = 30.0
"""Seconds beyond the sweep's timeout after which the driver kills a worker stuck in one run."""

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Set to 1 for the workers unless already set."""

MAX_WORKER_DEATHS = 2
"""A run during which this many workers died is a ``worker-died`` row (not tried again)."""

START_TIMEOUT = 300.0
"""Seconds a new worker may take to import ccmc and read the plan (the first run after an
install also compiles numba's loops, ~20 s)."""


def _worker_main(conn: Connection, plan_bytes: bytes) -> None:
    """A worker process: read the plan, then run batches until told to stop (None)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides when workers stop
    from ccmc.sweep.worker import run_batch

    plan = pickle.loads(plan_bytes)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        batch_id, indices = message

        def send(row: dict[str, Any], batch: int = batch_id) -> None:
            conn.send(("row", batch, row))

        try:
            run_batch(plan, indices, on_row=send)
        except (EOFError, OSError, BrokenPipeError):
            return
        except Exception as exc:
            conn.send(("fail", batch_id, f"{type(exc).__name__}: {exc}"))
        conn.send(("done", batch_id, None))


@dataclass
class _Worker:
    process: Any
    conn: Connection
    pid: int = 0
    ready: bool = False
    batch: int | None = None
    remaining: deque[int] = field(default_factory=deque)
    since: float = 0.0
    """When the run in progress started (as the driver knows it: the batch sent, or the last row)."""
    born: float = 0.0


class LocalPool:
    """``workers`` processes; :meth:`run` feeds them batches and hands every row to ``on_row``."""

    name = "local"

    def __init__(self, plan: Plan, workers: int) -> None:
        self.plan = plan
        self.size = workers
        self._context = multiprocessing.get_context("spawn")
        self._plan_bytes = pickle.dumps(plan)
        self._workers: list[_Worker] = []
        self.deaths = 0
        """Workers that died during the sweep (and were replaced)."""

    def worker_pids(self) -> list[int]:
        """Process ids of the workers now running (for tests that kill one)."""
        return [w.pid for w in self._workers if w.pid]

    def _start_worker(self) -> _Worker:
        parent, child = self._context.Pipe()
        process = self._context.Process(
            target=_worker_main, args=(child, self._plan_bytes), daemon=True, name="ccmc-sweep-worker"
        )
        # one thread of linear algebra per worker (as Dask's workers): N workers use N cores
        saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
        os.environ.update({k: "1" for k in THREAD_VARIABLES if k not in os.environ})
        try:
            process.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
        child.close()
        worker = _Worker(process, parent, born=time.monotonic())
        self._workers.append(worker)
        return worker

    def run(self, batches: Iterator[list[int]], on_row: Callable[[dict[str, Any]], None]) -> None:
        """Run every batch; returns when all rows were handed to ``on_row`` (or raises on Ctrl-C)."""
        queue: deque[tuple[int, list[int]]] = deque()
        attempts: dict[int, int] = {}
        source = iter(batches)
        exhausted = False
        next_id = 0
        timeout = self.plan.spec.timeout + HARD_TIMEOUT_GRACE
        for _ in range(self.size):
            self._start_worker()
        try:
            while True:
                while not exhausted and len(queue) < 2 * self.size:
                    batch = next(source, None)
                    if batch is None:
                        exhausted = True
                    else:
                        queue.append((next_id, list(batch)))
                        next_id += 1
                for w in self._workers:
                    if w.ready and w.batch is None and queue:
                        batch_id, indices = queue.popleft()
                        w.batch, w.remaining, w.since = batch_id, deque(indices), time.monotonic()
                        with suppress(OSError):  # it died: found below by its sentinel
                            w.conn.send((batch_id, indices))
                busy = [w for w in self._workers if w.batch is not None or not w.ready]
                if exhausted and not queue and all(w.batch is None for w in self._workers):
                    return
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=1.0)
                for w in list(self._workers):
                    if w.conn in ready:
                        self._read(w, on_row)
                    if w.process.sentinel in ready or not w.process.is_alive():
                        self._read(w, on_row)  # what it sent before it died
                        self._lost(w, queue, attempts, on_row, "died")
                now = time.monotonic()
                for w in list(self._workers):
                    if w.batch is not None and now - w.since > timeout:
                        self._kill(w)
                        index = w.remaining.popleft()
                        limit = self.plan.spec.timeout
                        text = f"the run took longer than the timeout ({limit:g} s) and its worker was stopped"
                        on_row(error_row(self.plan, index, "timeout", text))
                        self._lost(w, queue, attempts, on_row, "stopped")
                    elif not w.ready and now - w.born > START_TIMEOUT:
                        self._kill(w)
                        raise CcmcError(f"a sweep worker did not start within {START_TIMEOUT:g} s")
        except BaseException:
            # Ctrl-C, SIGTERM or an error: the runs in progress are lost either way (--resume
            # redoes them), so the workers are stopped now rather than after their batches
            for w in self._workers:
                self._kill(w)
            raise
        finally:
            self.close()

    def _read(self, w: _Worker, on_row: Callable[[dict[str, Any]], None]) -> None:
        try:
            while w.conn.poll():
                kind, _, payload = _message(w.conn.recv())
                if kind == "ready":
                    w.ready, w.pid = True, int(payload)
                elif kind == "row":
                    if w.remaining and payload["index"] == w.remaining[0]:
                        w.remaining.popleft()
                    w.since = time.monotonic()
                    on_row(payload)
                elif kind == "fail":
                    for index in w.remaining:
                        on_row(error_row(self.plan, index, "exception", str(payload)))
                    w.remaining.clear()
                elif kind == "done":
                    w.batch = None
                    w.remaining.clear()
        except (EOFError, OSError):
            pass

    def _lost(
        self,
        w: _Worker,
        queue: deque[tuple[int, list[int]]],
        attempts: dict[int, int],
        on_row: Callable[[dict[str, Any]], None],
        how: str,
    ) -> None:
        """A worker is gone: queue its batch's unfinished runs again (or give up on a run that kills workers)."""
        if w in self._workers:
            self._workers.remove(w)
        w.conn.close()
        w.process.join(timeout=5)
        if not w.ready:  # it died before it could run anything: starting more would not help
            raise CcmcError(
                f"a sweep worker exited while starting (exit code {w.process.exitcode}); "
                "run with CCMC_DEBUG=1 or try --workers 1 to see why"
            )
        self.deaths += 1
        left = list(w.remaining)
        if left and how == "died":
            first = left[0]
            attempts[first] = attempts.get(first, 0) + 1
            if attempts[first] >= MAX_WORKER_DEATHS:
                code = w.process.exitcode
                text = f"{MAX_WORKER_DEATHS} workers died running this run (last exit code {code})"
                on_row(error_row(self.plan, first, "worker-died", text))
                left = left[1:]
        if left:
            queue.appendleft((-1 - self.deaths, left))
        self._start_worker()

    def _kill(self, w: _Worker) -> None:
        if w.process.is_alive():
            w.process.kill()
        w.process.join(timeout=5)

    def close(self) -> None:
        """Stop every worker (politely, then by force)."""
        for w in self._workers:
            with suppress(OSError):
                w.conn.send(None)
        deadline = time.monotonic() + 5
        for w in self._workers:
            w.process.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join(timeout=5)
            w.conn.close()
        self._workers = []


def _message(message: Any) -> tuple[str, Any, Any]:
    if message[0] == "ready":
        return "ready", None, message[1]
    return message[0], message[1], message[2]
