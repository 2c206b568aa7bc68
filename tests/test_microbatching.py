import asyncio
import threading
from collections.abc import Callable

import pytest

from mmintent.serving.microbatching import MicroBatcher, Overloaded


def run(coroutine):
    return asyncio.run(coroutine)



def failing_on_negatives(calls: list) -> Callable[[list], list]:
    """A model that records each call's items in ``calls``, answers 10 x each item and raises
    when an item is negative."""
    def checked(items):
        calls.append(list(items))
        if any(item < 0 for item in items):
            raise ValueError("negative item")
        return [10 * item for item in items]

    return checked

def test_concurrent_submissions_share_calls_and_keep_order():
    calls = []

    def double(items):
        calls.append(list(items))
        return [2 * item for item in items]

    async def scenario():
        batcher = MicroBatcher(double, max_items=8)
        await batcher.start()
        # all queued before the loop runs: coalesced into calls of at most 8 items
        results = await asyncio.gather(*(batcher.submit([i, 100 + i]) for i in range(10)))
        await batcher.stop()
        return batcher, results

    batcher, results = run(scenario())
    assert results == [[2 * i, 200 + 2 * i] for i in range(10)]
    assert sum(len(call) for call in calls) == 20
    assert max(len(call) for call in calls) <= 8
    assert len(calls) < 10
    assert (batcher.calls, batcher.items) == (len(calls), 20)


def test_a_lone_submission_goes_straight_through():
    async def scenario():
        batcher = MicroBatcher(lambda items: [i + 1 for i in items], max_items=4)
        await batcher.start()
        first = await batcher.submit([1])
        second = await batcher.submit([1, 2, 3, 4, 5, 6])  # larger than max_items: runs alone
        await batcher.stop()
        return first, second, batcher.calls

    assert run(scenario()) == ([2], [2, 3, 4, 5, 6, 7], 2)


def test_the_model_runs_off_the_event_loop_thread():
    threads = []

    def record(items):
        threads.append(threading.current_thread().name)
        return items

    async def scenario():
        batcher = MicroBatcher(record, max_items=4)
        await batcher.start()
        await batcher.submit(["x"])
        await batcher.stop()

    run(scenario())
    assert threads and threads[0].startswith("mmintent-model")


def test_errors_reach_every_waiting_request_and_the_loop_survives():
    state = {"fail": True}

    def flaky(items):
        if state["fail"]:
            raise ValueError("model failed")
        return items

    async def scenario():
        batcher = MicroBatcher(flaky, max_items=8)
        await batcher.start()
        outcomes = await asyncio.gather(*(batcher.submit([i]) for i in range(3)),
                                        return_exceptions=True)
        state["fail"] = False
        after = await batcher.submit(["ok"])
        await batcher.stop()
        return outcomes, after

    outcomes, after = run(scenario())
    assert all(isinstance(o, ValueError) for o in outcomes)
    assert after == ["ok"]


def test_wrong_result_count_is_an_error():
    async def scenario():
        batcher = MicroBatcher(lambda items: items[:-1], max_items=8)
        await batcher.start()
        try:
            with pytest.raises(RuntimeError, match="0 results for 1 items"):
                await batcher.submit([1])
        finally:
            await batcher.stop()

    run(scenario())


def test_submit_before_start_is_refused():
    async def scenario():
        with pytest.raises(RuntimeError, match="before start"):
            await MicroBatcher(lambda items: items, max_items=2).submit([1])

    run(scenario())


def test_a_bad_submission_never_fails_its_neighbours():
    """A shared call that raises because of one submission's item is run again per
    submission: only that submission gets the error, every other one its answers."""
    calls = []
    checked = failing_on_negatives(calls)

    async def scenario():
        batcher = MicroBatcher(checked, max_items=64)
        await batcher.start()
        outcomes = await asyncio.gather(
            *(batcher.submit([i, -1] if i == 3 else [i, i + 1]) for i in range(8)),
            return_exceptions=True)
        await batcher.stop()
        return batcher, outcomes

    batcher, outcomes = run(scenario())
    assert isinstance(outcomes[3], ValueError)
    for i, outcome in enumerate(outcomes):
        if i != 3:
            assert outcome == [10 * i, 10 * (i + 1)]
    assert any(len(call) > 2 for call in calls)  # they did share a call first
    assert batcher.items == 14


# ---- fair scheduling ------------------------------------------------------------------------

class Gate:
    """A model function whose calls wait for the test's permission, one permit per call, so
    that a test decides what is queued while a call runs (no timing involved)."""

    def __init__(self, answer=lambda item: 10 * item) -> None:
        self.calls: list[list] = []
        self.permits = threading.Semaphore(0)
        self.entered = threading.Semaphore(0)
        self.answer = answer

    def __call__(self, items):
        self.calls.append(list(items))
        self.entered.release()
        self.permits.acquire()
        return [self.answer(item) for item in items]

    async def running(self) -> None:
        """Until a call has entered the model (and waits for its permit)."""
        while not self.entered.acquire(blocking=False):
            await asyncio.sleep(0.001)


def test_a_bulk_submission_runs_in_bounded_chunks_in_order():
    calls = []

    def record(items):
        calls.append(list(items))
        return [-item for item in items]

    async def scenario():
        # size: the item itself; a call's work: its count times its largest size
        batcher = MicroBatcher(record, max_items=4, size=float, max_call_size=12)
        await batcher.start()
        results = await batcher.submit([1, 2, 3, 1, 1, 1, 1, 1, 1, 7, 1, 20], bulk=True)
        await batcher.stop()
        return results, batcher

    results, batcher = run(scenario())
    assert results == [-1, -2, -3, -1, -1, -1, -1, -1, -1, -7, -1, -20]
    assert calls == [[1, 2, 3, 1], [1, 1, 1, 1], [1], [7], [1], [20]]
    assert batcher.bulk_items_in_flight == 0 and batcher.items == 12


def test_a_single_command_goes_before_the_rest_of_a_batch():
    """While a batch's chunk runs, a single command arrives: it is answered by the next call,
    while the batch still has chunks to run."""
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=2)
        await batcher.start()
        bulk = asyncio.create_task(batcher.submit(list(range(10)), bulk=True))
        await gate.running()  # the batch's first chunk is in the model
        single = asyncio.create_task(batcher.submit([99]))
        await asyncio.sleep(0)
        gate.permits.release()  # the first chunk ends
        await gate.running()
        gate.permits.release()
        answered = await single
        pending = batcher.bulk_items_in_flight
        for _ in range(4):
            await gate.running()
            gate.permits.release()
        return answered, pending, await bulk, batcher

    answered, pending, bulk, batcher = run(scenario())
    assert answered == [990]
    assert pending == 10  # the batch was still in flight when the single was answered
    assert bulk == [10 * i for i in range(10)]
    assert gate.calls == [[0, 1], [99], [2, 3], [4, 5], [6, 7], [8, 9]]
    run(batcher.stop())


def test_bulk_work_is_not_starved_by_interactive_work():
    """With single commands always waiting, calls alternate between them and the batch."""
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=1)
        await batcher.start()
        singles = [asyncio.create_task(batcher.submit([100 + i])) for i in range(6)]
        await gate.running()  # the first single is in the model
        bulk = asyncio.create_task(batcher.submit([0, 1, 2], bulk=True))
        await asyncio.sleep(0)
        gate.permits.release()
        for _ in range(8):
            await gate.running()
            gate.permits.release()
        await asyncio.gather(*singles)
        results = await bulk
        await batcher.stop()
        return results

    assert run(scenario()) == [0, 10, 20]
    assert gate.calls == [[100], [0], [101], [1], [102], [2], [103], [104], [105]]


def test_batches_take_turns_chunk_by_chunk():
    """A short batch submitted after a long one is not stuck behind it."""
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=2)
        await batcher.start()
        long = asyncio.create_task(batcher.submit(list(range(8)), bulk=True))
        await gate.running()
        short = asyncio.create_task(batcher.submit([50, 51], bulk=True))
        await asyncio.sleep(0)
        gate.permits.release()
        await gate.running()
        gate.permits.release()
        short_results = await short
        done_long = long.done()
        for _ in range(3):
            await gate.running()
            gate.permits.release()
        results = await long
        await batcher.stop()
        return short_results, done_long, results

    short_results, done_long, long_results = run(scenario())
    assert short_results == [500, 510] and not done_long
    assert long_results == [10 * i for i in range(8)]
    assert gate.calls == [[0, 1], [50, 51], [2, 3], [4, 5], [6, 7]]


def test_bulk_items_in_flight_are_capped():
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=2, max_bulk_items=5)
        await batcher.start()
        first = asyncio.create_task(batcher.submit([1, 2, 3, 4], bulk=True))
        await gate.running()
        with pytest.raises(Overloaded, match="4 batch items in flight, at most 5") as refused:
            await batcher.submit([5, 6], bulk=True)
        fits = asyncio.create_task(batcher.submit([7], bulk=True))  # 5 in flight: admitted
        await asyncio.sleep(0)
        in_flight = batcher.bulk_items_in_flight
        single = asyncio.create_task(batcher.submit([8]))  # interactive work is not capped
        for _ in range(3):
            gate.permits.release()
            await gate.running()
        gate.permits.release()
        results = await asyncio.gather(first, fits, single)
        after = batcher.bulk_items_in_flight
        # a lone batch larger than the cap runs when nothing else is in flight
        gate.permits.release(10)
        alone = await batcher.submit(list(range(8)), bulk=True)
        await batcher.stop()
        return refused.value, in_flight, results, after, alone

    refused, in_flight, results, after, alone = run(scenario())
    assert refused.retry_after_s >= 1 and isinstance(refused.retry_after_s, int)
    assert in_flight == 5
    assert results == [[10, 20, 30, 40], [70], [80]]
    assert gate.calls[:4] == [[1, 2], [8], [7], [3, 4]]
    assert after == 0
    assert alone == [10 * i for i in range(8)]


def test_retry_after_follows_the_measured_time_per_item():
    def slow(items):
        import time

        time.sleep(0.01 * len(items))
        return items

    async def scenario():
        batcher = MicroBatcher(slow, max_items=4, max_bulk_items=200)
        await batcher.start()
        await batcher.submit([0] * 8, bulk=True)  # measures ~0.01 s an item
        first = asyncio.create_task(batcher.submit([0] * 200, bulk=True))
        await asyncio.sleep(0)
        with pytest.raises(Overloaded) as refused:
            await batcher.submit([0] * 150, bulk=True)
        await batcher.stop()
        with pytest.raises(RuntimeError, match="shutting down"):
            await first
        return refused.value

    refused = run(scenario())
    # 150 of the 200 items ahead must drain: about 1.5 s at 0.01 s an item
    assert 2 <= refused.retry_after_s <= 6


def test_a_failing_chunk_fails_only_its_batch_and_stops_it():
    calls = []
    checked = failing_on_negatives(calls)

    async def scenario():
        batcher = MicroBatcher(checked, max_items=2)
        await batcher.start()
        outcomes = await asyncio.gather(
            batcher.submit([1, 2, -3, 4, 5, 6], bulk=True), batcher.submit([7, 8, 9], bulk=True),
            batcher.submit([10]), return_exceptions=True)
        in_flight = batcher.bulk_items_in_flight
        await batcher.stop()
        return outcomes, in_flight

    (bad, good, single), in_flight = run(scenario())
    assert isinstance(bad, ValueError)
    assert good == [70, 80, 90] and single == [100]
    assert [5, 6] not in calls  # the failed batch's later chunks never ran
    assert in_flight == 0


def test_a_cancelled_batch_runs_no_further_chunks():
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=2)
        await batcher.start()
        bulk = asyncio.create_task(batcher.submit(list(range(6)), bulk=True))
        await gate.running()
        bulk.cancel()
        await asyncio.sleep(0)
        gate.permits.release()
        single = asyncio.create_task(batcher.submit([9]))
        await gate.running()
        gate.permits.release()
        answered = await single
        in_flight = batcher.bulk_items_in_flight
        await batcher.stop()
        return answered, in_flight

    answered, in_flight = run(scenario())
    assert answered == [90] and in_flight == 0
    assert gate.calls == [[0, 1], [9]]


def test_single_commands_share_calls_within_the_budget():
    """Interactive submissions coalesce up to the call's work budget, counted as the number
    of items times the largest (DIET pads a call's texts to its longest)."""
    gate = Gate()

    async def scenario():
        batcher = MicroBatcher(gate, max_items=64, size=float, max_call_size=10)
        await batcher.start()
        first = asyncio.create_task(batcher.submit([1]))
        await gate.running()
        rest = [asyncio.create_task(batcher.submit([size])) for size in (1, 1, 1, 5, 1, 1)]
        await asyncio.sleep(0)
        gate.permits.release(10)
        results = await asyncio.gather(first, *rest)
        await batcher.stop()
        return results

    assert run(scenario()) == [[10], [10], [10], [10], [50], [10], [10]]
    assert gate.calls == [[1], [1, 1, 1], [5, 1], [1]]
