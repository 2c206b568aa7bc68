"""Micro-batching: requests that arrive together share one model call.

A model call has a fixed cost that dwarfs the per-item cost (DIET-M on 2 CPUs: ~2.5 ms for 1
command, ~3 ms for 32), so under concurrent load the service answers many requests with one
call. Nothing waits on purpose: while one call runs, new requests queue up, and the next call
takes all of them (up to ``max_items``). A lone request goes straight through, so at low load
latency is that of a single call. The model runs in one worker thread, leaving the event loop
free to read and validate the next requests meanwhile (torch releases the GIL in its kernels).

One bad submission never fails its neighbours: when a shared call raises, each submission of
it runs again alone, so only the one at fault gets the error (and the others the same answers
they would have had alone: a model's answer for an item does not depend on the other items).
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Generic, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")


class MicroBatcher(Generic[Item, Result]):
    """Runs ``run(items) -> results`` (same length, same order) on coalesced submissions."""

    def __init__(self, run: Callable[[list[Item]], Sequence[Result]], max_items: int) -> None:
        self._run = run
        self._max_items = max_items  # most items per call (one larger submission runs alone)
        self._pending: deque[tuple[list[Item], asyncio.Future]] = deque()
        self._wakeup: asyncio.Event | None = None
        self._task: asyncio.Task | None = None
        self._executor: ThreadPoolExecutor | None = None
        self.calls = 0  # model calls made
        self.items = 0  # items answered

    async def start(self) -> None:
        """Start the batching loop on the running event loop."""
        self._wakeup = asyncio.Event()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mmintent-model")
        self._task = asyncio.create_task(self._loop(), name="mmintent-batcher")

    async def stop(self) -> None:
        """Stop the loop; submissions still waiting fail with RuntimeError."""
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        while self._pending:
            _, future = self._pending.popleft()
            if not future.done():
                future.set_exception(RuntimeError("the service is shutting down"))
        if self._executor is not None:
            self._executor.shutdown(wait=True)

    async def submit(self, items: list[Item]) -> list[Result]:
        """The results of ``items``, computed in a call shared with concurrent submissions."""
        if self._wakeup is None:
            raise RuntimeError("MicroBatcher.submit before start")
        future = asyncio.get_running_loop().create_future()
        self._pending.append((items, future))
        self._wakeup.set()
        return await future

    def _take(self) -> list[tuple[list[Item], asyncio.Future]]:
        jobs = [self._pending.popleft()]
        count = len(jobs[0][0])
        while self._pending and count + len(self._pending[0][0]) <= self._max_items:
            jobs.append(self._pending.popleft())
            count += len(jobs[-1][0])
        return [(items, future) for items, future in jobs if not future.cancelled()]

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self._wakeup.wait()
            self._wakeup.clear()
            while self._pending:
                jobs = self._take()
                if not jobs:
                    continue
                try:
                    await self._answer(loop, jobs)
                except asyncio.CancelledError:
                    for _, future in jobs:
                        if not future.done():
                            future.set_exception(RuntimeError("the service is shutting down"))
                    raise

    async def _answer(self, loop: asyncio.AbstractEventLoop,
                      jobs: list[tuple[list[Item], asyncio.Future]]) -> None:
        """One call for all ``jobs``; if it fails, one call per job, so that the error reaches
        only the job at fault and every waiting request gets an answer or an error."""
        flat = [item for items, _ in jobs for item in items]
        try:
            results = await loop.run_in_executor(self._executor, self._run, flat)
            if len(results) != len(flat):
                raise RuntimeError(f"{len(results)} results for {len(flat)} items")
        except Exception as error:
            if len(jobs) > 1:
                for job in jobs:
                    await self._answer(loop, [job])
                return
            if not jobs[0][1].done():
                jobs[0][1].set_exception(error)
            return
        self.calls += 1
        self.items += len(flat)
        offset = 0
        for items, future in jobs:
            if not future.done():
                future.set_result(list(results[offset:offset + len(items)]))
            offset += len(items)
