"""The cluster engine: the same batches on a Dask distributed cluster (``pip install 'ccmc[cluster]'``).

Every batch is one Dask task running :func:`ccmc.sweep.worker.run_batch`, the function the
local pool runs; the plan is scattered to every worker once. Dask recomputes the tasks of a
worker that dies on another worker; a batch whose workers keep dying (Dask's
``KilledWorker``, after ``distributed.scheduler.allowed-failures`` deaths) is split into one
task per run, and a single run that still kills its workers is a ``worker-died`` row. A
task that fails in another way (which :func:`run_batch` does not do for a run's own faults)
gives its runs ``exception`` rows. Workers need ccmc installed (the same version).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from ccmc.errors import CcmcError
from ccmc.sweep.plan import Plan
from ccmc.sweep.run import error_row

IN_FLIGHT_PER_WORKER = 4
"""Batches submitted ahead per worker thread (enough to keep it busy, few enough to stop quickly)."""


def import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise CcmcError(
            "--scheduler needs Dask distributed: pip install 'ccmc[cluster]' (dask[distributed] and pyarrow)"
        ) from None
    return distributed


class DaskEngine:
    """Runs batches on the cluster of ``client`` (a ``distributed.Client``) or at ``address``."""

    name = "dask"

    def __init__(self, plan: Plan, address: str | None = None, client: Any = None) -> None:
        distributed = import_distributed()
        self.plan = plan
        self._own = client is None
        if client is None:
            try:
                client = distributed.Client(address, timeout="30s")
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise CcmcError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.client = client
        threads = sum(client.nthreads().values())
        self.size = max(1, threads)
        self.deaths = 0

    def run(self, batches: Iterator[list[int]], on_row: Callable[[dict[str, Any]], None]) -> None:
        distributed = import_distributed()
        import uuid

        from ccmc.sweep.worker import run_batch

        plan_future = self.client.scatter(self.plan, broadcast=True, hash=False)
        session = uuid.uuid4().hex[:8]  # keys of an earlier session on the same scheduler are not reused
        pending = distributed.as_completed()
        meta: dict[str, list[int]] = {}
        count = [0]
        source = iter(batches)

        def submit(indices: list[int]) -> None:
            count[0] += 1
            key = f"ccmc-sweep-{self.plan.id[:12]}-{session}-{count[0]}"
            future = self.client.submit(run_batch, plan_future, indices, key=key, pure=False, retries=0)
            meta[future.key] = indices
            pending.add(future)

        def refill() -> None:
            while pending.count() < IN_FLIGHT_PER_WORKER * self.size:
                batch = next(source, None)
                if batch is None:
                    return
                submit(list(batch))

        refill()
        try:
            for future in pending:
                indices = meta.pop(future.key)
                try:
                    rows = future.result()
                except distributed.KilledWorker:
                    self.deaths += 1
                    if len(indices) > 1:
                        for index in indices:
                            submit([index])
                    else:
                        text = "Dask's workers died running this run (KilledWorker)"
                        on_row(error_row(self.plan, indices[0], "worker-died", text))
                    refill()
                    continue
                except Exception as exc:
                    for index in indices:
                        on_row(error_row(self.plan, index, "exception", f"{type(exc).__name__}: {exc}"))
                    refill()
                    continue
                finally:
                    future.release()
                for row in rows:
                    on_row(row)
                refill()
        finally:
            for key in list(meta):
                self.client.cancel(distributed.Future(key, client=self.client))
            if self._own:
                self.client.close()

    def close(self) -> None:
        if self._own:
            self.client.close()
