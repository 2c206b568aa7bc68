"""Micro-batching with fair scheduling: requests that arrive together share one model call,
and a single command never waits behind someone's bulk job.

A model call has a fixed cost that dwarfs the per-item cost of a short command (DIET-M on 2
CPUs: ~2.5 ms for 1 command, ~3 ms for 32), so under concurrent load the service answers many
requests with one call. Nothing waits on purpose: while one call runs, new requests queue up,
and the next call takes as many of them as its budget allows. A lone request goes straight
through, so at low load latency is that of a single call. The model runs in one worker
thread, leaving the event loop free to read and validate the next requests meanwhile (torch
releases the GIL in its kernels).

Submissions come in two classes, and the scheduler treats them differently:

- interactive (``submit(items)``: ``/parse``, ``/parse/audio``): served first-come first-served,
  several coalesced into one call;
- bulk (``submit(items, bulk=True)``: ``/parse/batch``): split into chunks of one call each,
  the bulk submissions taking turns chunk by chunk (round robin), so a short batch is not
  stuck behind a long one either.

Every call, of either class, holds at most ``max_items`` items and at most ``max_call_size``
of work (at least one item), the work of a call being its item count times its largest
item's ``size``: DIET pads every text of a call to the longest, so one long text among short
ones costs nearly as much as all long. While both classes wait, calls alternate between them:
a single command waits for at most the call running when it arrives and one bulk chunk, never
for a whole batch, and bulk work still gets half of the model under any interactive load.

Bulk work is admitted up to ``max_bulk_items`` items in flight (admitted and not yet
answered): a bulk submission that would go over it is refused at once with ``Overloaded``,
which says in how many seconds the work ahead of it should have drained (from the measured
time per bulk item), so that a flood of batches is pushed back to its clients instead of
queueing without bound in the server's memory.

One bad submission never fails its neighbours: when a call shared by several interactive
submissions raises, each of them runs again alone, so only the one at fault gets the error
(and the others the same answers they would have had alone: a model's answer for an item
does not depend on the other items). A bulk chunk holds one submission's items only; when it
raises, that submission gets the error and its other chunks are not run.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Generic, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")

MAX_RETRY_AFTER_S = 60  # the longest Retry-After given (the estimate past it is not worth much)


class Overloaded(Exception):
    """A bulk submission refused because the bulk work in flight is at its cap; try again
    after ``retry_after_s`` seconds (a whole number, at least 1)."""

    def __init__(self, message: str, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


@dataclass
class _Job:
    """One submission: its items, the results so far, where its next chunk starts."""

    items: list
    future: asyncio.Future
    bulk: bool
    results: list = field(default_factory=list)
    next: int = 0


class MicroBatcher(Generic[Item, Result]):
    """Runs ``run(items) -> results`` (same length, same order) on coalesced submissions,
    scheduled fairly between interactive and bulk work (see the module's description)."""

    def __init__(self, run: Callable[[list[Item]], Sequence[Result]], max_items: int,
                 size: Callable[[Item], float] | None = None,
                 max_call_size: float | None = None,
                 max_bulk_items: int | None = None) -> None:
        for name, value in (("max_items", max_items), ("max_call_size", max_call_size),
                            ("max_bulk_items", max_bulk_items)):
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        self._run = run
        self._max_items = max_items  # most items per call
        self._size = size or (lambda item: 1.0)
        self._max_call_size = max_call_size if max_call_size is not None else math.inf
        self._max_bulk_items = max_bulk_items  # None: no cap
        self._interactive: deque[_Job] = deque()
        self._bulk: deque[_Job] = deque()  # round robin: the job at the head runs next
        self._bulk_in_flight = 0  # items of admitted bulk jobs not yet answered
        self._bulk_item_s: float | None = None  # measured seconds per bulk item (moving mean)
        self._last_was_interactive = False
        self._wakeup: asyncio.Event | None = None
        self._task: asyncio.Task | None = None
        self._executor: ThreadPoolExecutor | None = None
        self.calls = 0  # model calls made
        self.items = 0  # items answered

    @property
    def bulk_items_in_flight(self) -> int:
        """Items of bulk submissions admitted and not yet answered."""
        return self._bulk_in_flight

    @property
    def interactive_waiting(self) -> int:
        """Interactive submissions waiting for a call (not counting the running call)."""
        return len(self._interactive)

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
        for queue in (self._interactive, self._bulk):
            while queue:
                self._fail(queue.popleft(), RuntimeError("the service is shutting down"))
        if self._executor is not None:
            self._executor.shutdown(wait=True)

    async def submit(self, items: list[Item], bulk: bool = False) -> list[Result]:
        """The results of ``items``: interactive work in a call shared with concurrent
        interactive submissions; with ``bulk``, in chunks that take turns with other work.
        Raises ``Overloaded`` (before anything runs) when a bulk submission would take the
        bulk items in flight over ``max_bulk_items``."""
        if self._wakeup is None:
            raise RuntimeError("MicroBatcher.submit before start")
        future = asyncio.get_running_loop().create_future()
        job = _Job(list(items), future, bulk)
        if bulk:
            self._admit(len(job.items))
            self._bulk_in_flight += len(job.items)
            self._bulk.append(job)
        else:
            self._interactive.append(job)
        self._wakeup.set()
        return await future

    def _admit(self, count: int) -> None:
        """Refuse ``count`` more bulk items over the cap (a lone job is always admitted, so
        that a cap below a job's size still lets it run when nothing else is in flight)."""
        cap = self._max_bulk_items
        if cap is None or self._bulk_in_flight == 0 or self._bulk_in_flight + count <= cap:
            return
        ahead = sum(len(job.items) - job.next for job in self._bulk)
        per_item = self._bulk_item_s if self._bulk_item_s is not None else 0.0
        to_drain = min(ahead, self._bulk_in_flight + count - cap)
        retry = min(MAX_RETRY_AFTER_S, max(1, math.ceil(to_drain * per_item)))
        raise Overloaded(
            f"the service has {self._bulk_in_flight} batch items in flight, at most {cap}: "
            f"these {count} items would go over; retry after {retry} s", retry)

    # -- the scheduler -------------------------------------------------------------------------
    def _cost(self, count: int, largest: float) -> float:
        return count * largest

    def _take_interactive(self) -> list[_Job]:
        """The interactive jobs of the next call: first come first, within the budget."""
        jobs: list[_Job] = []
        count, largest = 0, 0.0
        while self._interactive:
            job = self._interactive[0]
            if job.future.done():  # cancelled by its caller
                self._interactive.popleft()
                continue
            size = max((self._size(item) for item in job.items), default=0.0)
            if jobs and (count + len(job.items) > self._max_items or self._cost(
                    count + len(job.items), max(largest, size)) > self._max_call_size):
                break
            jobs.append(self._interactive.popleft())
            count, largest = count + len(job.items), max(largest, size)
        return jobs

    def _take_bulk(self) -> tuple[_Job, int] | None:
        """The bulk job at the head of the round robin and the end of its next chunk."""
        while self._bulk:
            job = self._bulk[0]
            if job.future.done():
                self._finish_bulk(self._bulk.popleft())
                continue
            end, largest = job.next, 0.0
            while end < len(job.items) and end - job.next < self._max_items:
                size = max(largest, self._size(job.items[end]))
                if end > job.next and self._cost(end - job.next + 1, size) > self._max_call_size:
                    break
                end, largest = end + 1, size
            return job, end
        return None

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self._wakeup.wait()
            self._wakeup.clear()
            while self._interactive or self._bulk:
                # alternate while both wait; otherwise whichever waits
                interactive = bool(self._interactive) and not (
                    self._bulk and self._last_was_interactive)
                running: list[_Job] = []
                try:
                    if interactive:
                        running = self._take_interactive()
                        if running:
                            await self._answer(loop, running)
                    else:
                        taken = self._take_bulk()
                        if taken is not None:
                            running = [taken[0]]
                            await self._answer_chunk(loop, *taken)
                except asyncio.CancelledError:
                    for job in running:
                        self._fail(job, RuntimeError("the service is shutting down"))
                    raise
                self._last_was_interactive = interactive

    async def _answer(self, loop: asyncio.AbstractEventLoop, jobs: list[_Job]) -> None:
        """One call for the interactive ``jobs``; if it fails, one call per job, so that the
        error reaches only the job at fault and every waiting request gets an answer or an
        error."""
        flat = [item for job in jobs for item in job.items]
        try:
            results = await self._call(loop, flat)
        except Exception as error:
            if len(jobs) > 1:
                for job in jobs:
                    await self._answer(loop, [job])
                return
            self._fail(jobs[0], error)
            return
        offset = 0
        for job in jobs:
            if not job.future.done():
                job.future.set_result(list(results[offset:offset + len(job.items)]))
            offset += len(job.items)

    async def _answer_chunk(self, loop: asyncio.AbstractEventLoop, job: _Job, end: int) -> None:
        """The bulk ``job``'s next chunk, up to ``end``; the job moves to the back of the
        round robin, or is answered when this was its last chunk."""
        chunk = job.items[job.next:end]
        began = time.perf_counter()
        try:
            results = await self._call(loop, chunk)
        except Exception as error:
            self._bulk.remove(job)
            self._finish_bulk(job)
            self._fail(job, error)
            return
        per_item = (time.perf_counter() - began) / len(chunk)
        self._bulk_item_s = per_item if self._bulk_item_s is None else \
            0.8 * self._bulk_item_s + 0.2 * per_item
        job.results.extend(results)
        job.next = end
        self._bulk.remove(job)  # the head, or gone when its caller was cancelled meanwhile
        if job.next < len(job.items) and not job.future.done():
            self._bulk.append(job)
            return
        self._finish_bulk(job)
        if not job.future.done():
            job.future.set_result(job.results)

    async def _call(self, loop: asyncio.AbstractEventLoop, items: list) -> Sequence:
        results = await loop.run_in_executor(self._executor, self._run, items)
        if len(results) != len(items):
            raise RuntimeError(f"{len(results)} results for {len(items)} items")
        self.calls += 1
        self.items += len(items)
        return results

    def _finish_bulk(self, job: _Job) -> None:
        """Release the in-flight count of a bulk job that leaves the queue."""
        self._bulk_in_flight -= len(job.items)

    def _fail(self, job: _Job, error: BaseException) -> None:
        if not job.future.done():
            job.future.set_exception(error)
        if job.bulk and job in self._bulk:
            self._bulk.remove(job)
            self._finish_bulk(job)
