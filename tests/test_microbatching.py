import asyncio
import threading

import pytest

from mmintent.serving.microbatching import MicroBatcher


def run(coroutine):
    return asyncio.run(coroutine)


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

    def checked(items):
        calls.append(list(items))
        if any(item < 0 for item in items):
            raise ValueError("negative item")
        return [10 * item for item in items]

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
