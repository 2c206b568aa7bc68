"""The server's memory under a bounded flood of unique texts, and a normal request's latency
meanwhile.

Starts the real server (``python -m mmintent serve``) on a free port of 127.0.0.1, then
``--flooders`` clients each send ``/parse/batch`` requests of 64 distinct, never repeated
1,000-character texts (``--batches`` requests in all), while one probe client sends a normal
``/parse`` request every 50 ms. The server's resident memory (VmRSS) is sampled every 0.25 s.
Prints the probe's p50 / p99 / max latency alone (3 s before the flood) and during the flood,
the batches' latency and the flood's throughput, the RSS at start, its peak and at the end,
the machine's load average (the latencies are wall times: other work on the machine shows in
them), and whether the peak stayed under ``--ceiling`` MiB (exit status 1 if not, or on an
error). A batch refused with 503 (over the server's cap of batch items in flight) is sent
again after the seconds of its Retry-After header, as a client should; the refusals are
counted, not errors.

The probe's latency under the flood is what the service's fair scheduling is for
(``mmintent.serving.microbatching``): single commands go before batches, which run in bounded
chunks, so a command waits for at most about one chunk, not for the batches ahead of it.

Every flood text is new, so every one is featurised and offered to the text cache: without a
bound on the caches the RSS grows with every batch (the flood of the default settings took a
DIET-M server from about 500 to about 2,000 MiB before the caches were bounded).

    python benchmarks/bench_memory.py                    # trains a tiny DIET-M once
    python benchmarks/bench_memory.py --model /path/to/diet-m --batches 300
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_serve import HOST, Connection, free_port, rss_mib, wait_healthy  # noqa: E402

DEFAULT_MODEL_DIR = Path("runs/bench-memory/diet-m")
CEILING_MIB = 600.0
WORDS = ("pick", "up", "the", "book", "put", "it", "on", "shelf", "walk", "to", "mug", "turn",
         "left", "right", "grab", "table", "counter", "top", "carry", "across", "room", "red",
         "pillow", "chair", "desk", "lamp", "bring", "over", "drawer", "open", "sink", "knife")


def train_default_model(model_dir: Path) -> Path:
    """A tiny DIET-M with the dense spaCy features, one epoch on the synthetic data (once)."""
    if (model_dir / "config.json").is_file():
        return model_dir
    from mmintent.data.sources.synthetic import write_synthetic_dataset
    from mmintent.training.training import train

    print(f"training a tiny diet-m into {model_dir} ...", flush=True)
    data = write_synthetic_dataset(model_dir.parent / (model_dir.name + "-data"),
                                   annotations=(20, 5, 1), seed=0)
    train("diet-m", data, model_dir, seed=0, epochs=1, progress=False)
    return model_dir


def unique_text(rng: random.Random, number: int, length: int = 1000) -> str:
    """A command of ``length`` characters that no other call returns (its number is in it,
    and its made-up words are new)."""
    words = [f"item{number}"]
    while sum(len(w) + 1 for w in words) < length:
        words.append(rng.choice(WORDS) if rng.random() < 0.6 else
                     "".join(rng.choice("abcdefghijklmnopqrstuvwxyz") for _ in range(7)))
    return " ".join(words)[:length]


async def flood(port: int, flooders: int, batches: int, seed: int,
                latencies: list[float]) -> tuple[int, int, int]:
    """Sends the batches; returns (sent, errors, 503 refusals); ``latencies`` gets each
    answered batch's seconds from its first sending."""
    rng, sent, errors, refused, number = random.Random(seed), 0, 0, 0, 0

    async def flooder() -> None:
        nonlocal sent, errors, refused, number
        connection = Connection(port)
        try:
            while sent < batches:
                sent += 1
                items = []
                for _ in range(64):
                    number += 1
                    items.append({"text": unique_text(rng, number),
                                  "features": [0.3, 2.0, 2.0, 20.0]})
                body = json.dumps({"items": items}).encode()
                start = time.perf_counter()
                status, _ = await connection.post("/parse/batch", body)
                while status == 503 and "retry-after" in connection.headers:
                    refused += 1
                    await asyncio.sleep(float(connection.headers["retry-after"]))
                    status, _ = await connection.post("/parse/batch", body)
                latencies.append(time.perf_counter() - start)
                errors += status != 200
        finally:
            connection.close()

    await asyncio.gather(*(flooder() for _ in range(flooders)))
    return sent, errors, refused


async def probe(port: int, stop: threading.Event, latencies: list[float]) -> int:
    body = json.dumps({"text": "pick up the book", "features": [0.3, 2.0, 2.0, 20.0]}).encode()
    connection, errors = Connection(port), 0
    try:
        while not stop.is_set():
            start = time.perf_counter()
            status, _ = await connection.post("/parse", body)
            latencies.append(time.perf_counter() - start)
            errors += status != 200
            await asyncio.sleep(0.05)
    finally:
        connection.close()
    return errors


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=None,
                        help=f"model folder (default: a tiny diet-m trained into "
                             f"{DEFAULT_MODEL_DIR} once)")
    parser.add_argument("--batches", type=int, default=100,
                        help="flood requests of 64 unique texts in all (default 100)")
    parser.add_argument("--flooders", type=int, default=2, help="flood clients (default 2)")
    parser.add_argument("--ceiling", type=float, default=CEILING_MIB,
                        help=f"the RSS the server must stay under, MiB (default {CEILING_MIB:g})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the flood texts")
    parser.add_argument("--log", type=Path, default=Path("runs/bench-memory/server.log"))
    args = parser.parse_args(argv)

    model_dir = args.model or train_default_model(DEFAULT_MODEL_DIR)
    port = free_port()
    args.log.parent.mkdir(parents=True, exist_ok=True)
    with args.log.open("w") as log:
        server = subprocess.Popen(
            [sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir),
             "--host", HOST, "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_healthy(port, server)
        model = json.loads((model_dir / "config.json").read_text())["model"]
        samples, stop = [rss_mib(server.pid)], threading.Event()

        def sample() -> None:
            while not stop.wait(0.25):
                samples.append(rss_mib(server.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        # a normal request before the flood, for comparison
        quiet: list[float] = []
        quiet_stop = threading.Event()
        threading.Timer(3.0, quiet_stop.set).start()
        asyncio.run(probe(port, quiet_stop, quiet))
        latencies: list[float] = []
        batch_latencies: list[float] = []
        load_before = os.getloadavg()[0]

        async def flood_and_probe() -> tuple[tuple[int, int, int], int]:
            probe_stop = threading.Event()
            probing = asyncio.create_task(probe(port, probe_stop, latencies))
            began = time.perf_counter()
            flooded = await flood(port, args.flooders, args.batches, args.seed,
                                  batch_latencies)
            seconds = time.perf_counter() - began
            probe_stop.set()
            probe_errors = await probing
            print(f"flood: {flooded[0]} batches of 64 unique 1,000-character texts "
                  f"({flooded[0] * 64:,} texts) from {args.flooders} clients in "
                  f"{seconds:.1f} s ({flooded[0] * 64 / seconds:.1f} texts/s), {flooded[1]} "
                  f"errors, {flooded[2]} refusals (503) retried after Retry-After")
            return flooded, probe_errors

        (_, flood_errors, _), probe_errors = asyncio.run(flood_and_probe())
        load_after = os.getloadavg()[0]
        stop.set()
        sampler.join()
        end = rss_mib(server.pid)
    finally:
        server.terminate()
        server.wait(timeout=30)

    def quantiles(values: list[float]) -> str:
        ordered = sorted(values)
        pick = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1000  # noqa
        return (f"p50 {pick(0.5):.1f} ms, p99 {pick(0.99):.1f} ms, max {ordered[-1] * 1000:.1f} "
                f"ms ({len(ordered)} requests)")

    peak = max(samples)
    print(f"machine: {os.cpu_count()} cores, load average {load_before:.1f} before the flood, "
          f"{load_after:.1f} after")
    print(f"model: {model} from {model_dir}")
    print(f"normal /parse alone:        {quantiles(quiet)}")
    print(f"normal /parse during flood: {quantiles(latencies)}, {probe_errors} errors")
    print(f"/parse/batch during flood:  {quantiles(batch_latencies)}")
    print(f"server RSS: {samples[0]:.1f} MiB at start, peak {peak:.1f} MiB, {end:.1f} MiB at "
          f"the end")
    within = peak < args.ceiling and not flood_errors and not probe_errors
    print(f"ceiling {args.ceiling:g} MiB: {'within' if within else 'EXCEEDED or errors'}")
    return 0 if within else 1


if __name__ == "__main__":
    sys.exit(main())
