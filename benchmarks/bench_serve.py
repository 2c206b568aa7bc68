"""Latency, throughput and memory of ``mmintent serve`` under a bounded load, on loopback.

Starts the real server (``python -m mmintent serve``) as a subprocess on a free port of
127.0.0.1, then for each concurrency level (default 1, 8, 32 clients) runs a closed loop: every
client keeps one HTTP/1.1 keep-alive connection and sends ``POST /parse`` requests back to back
(commands x scenes in rotation) until the level's request count or time budget is spent.
Prints, per level, requests, errors (non-200 or an answer without a known intent), p50 / p99 /
max latency, throughput, the server's CPU time a request (all of it, and of it the event
loop's thread: HTTP, validation, JSON, scheduling; the rest is the model's thread), and its
resident memory (VmRSS) before and after, so one can see that memory stays flat. With
``--workers N`` the server is ``serve --workers N``: CPU is summed over its processes, and
memory is the sum of their proportional set sizes (PSS, a page the workers share counted once).

The load generator is a minimal asyncio HTTP client (no httpx) so that, on a 2-core machine,
as little CPU as possible is taken from the server being measured.

    python benchmarks/bench_serve.py                      # trains a small MLP-M once
    python benchmarks/bench_serve.py --model /path/to/diet-m-model --requests 3000
    python benchmarks/bench_serve.py --model MODEL --rooms data/full   # real rooms
    python benchmarks/bench_serve.py --model MODEL --rooms data/full --workers 2

With ``--rooms DATA`` (a prepared dataset folder), the requests are test rows of DATA placed in
their real ALFRED rooms (``rooms.parquet``: 19 to 82 objects each, the agent and the target
where the row puts them): every answer then finds the entities, grounds them among the room's
objects and plans on their ids, as a robot's request would.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

HOST = "127.0.0.1"  # loopback only: the benchmark never listens or connects elsewhere
DEFAULT_MODEL_DIR = Path("runs/bench-serve/mlp-m")

COMMANDS = ("pick up the book", "grab the mug", "put the book on the shelf",
            "move the book to the shelf", "walk to the desk", "bring it to the counter top",
            # long, ALFRED-like multi-intent commands (the transformer's cost grows with length)
            "Turn right and walk up to the couch. Pick up the red pillow off the couch. Turn "
            "around and walk across the room, then turn left and walk over to the black chair. "
            "Put the red pillow on the black chair.",
            "Pick up the book from the desk. Turn around and carry it to the shelf on the left.")


def scenes() -> list[dict]:
    def scene(target, holding, receptacle, heading):
        return {"agent": {"x": 1.0, "z": 1.0, "heading_deg": heading}, "holding": holding,
                "target": {"type": "Book", "x": target[0], "z": target[1]},
                "receptacle": {"type": "Shelf", "x": receptacle[0], "z": receptacle[1]}}

    return [scene((1.1, 1.3), False, (3.0, 4.0), 0.0), scene((1.3, 0.9), False, (3.0, 4.0), 0.0),
            scene((4.0, 5.0), False, (1.2, 1.2), 90.0), scene((1.0, 1.0), True, (1.2, 0.7), 0.0),
            scene((1.0, 1.0), True, (5.0, 2.0), 270.0)]


def request_bodies() -> list[bytes]:
    bodies = [json.dumps({"text": text, "scene": s}).encode() for text in COMMANDS
              for s in scenes()]
    bodies.append(json.dumps({"text": "pick up the book",
                              "features": [0.3, 2.0, 2.0, 100.0]}).encode())
    return bodies


def room_bodies(data: Path, count: int = 400, seed: int = 0) -> list[bytes]:
    """``count`` test rows of the prepared dataset ``data`` in their rooms, as request bodies."""
    import pandas as pd

    from mmintent.data.rooms import read_rooms, room_scene

    rows = pd.read_parquet(data / "test.parquet")
    rows = rows.sample(n=min(count, len(rows)), random_state=seed)
    rooms = read_rooms(data / "rooms.parquet")
    return [json.dumps({"text": row.text, "scene": room_scene(
        rooms[row.trial_id], (row.agent_x, row.agent_z), row.agent_heading, bool(row.holding),
        (row.target_x, row.target_z))}).encode() for row in rows.itertuples(index=False)]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind((HOST, 0))
        return probe.getsockname()[1]


def rss_mib(pid: int) -> float:
    """The resident set size of process ``pid`` in MiB (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


def processes(pid: int) -> list[int]:
    """``pid`` and its child processes (``serve --workers N``'s workers; Linux /proc)."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [pid] + [int(child) for child in children]


def memory_mib(pid: int) -> float:
    """The server's memory in MiB: its VmRSS, or with workers the sum of its processes'
    proportional set sizes (Pss: a page the forked workers share is counted once)."""
    tree = processes(pid)
    if len(tree) == 1:
        return rss_mib(pid)
    total = 0
    for process in tree:
        for line in Path(f"/proc/{process}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                total += int(line.split()[1])
    return total / 1024.0


def tree_cpu_seconds(pid: int, main_threads: bool = False) -> float:
    """CPU time of the server's processes so far, or of their main threads alone (each
    worker's event loop)."""
    return sum(cpu_seconds(process, process if main_threads else None)
               for process in processes(pid))


def cpu_seconds(pid: int, task: int | None = None) -> float:
    """User + system CPU time process ``pid`` (or its thread ``task``) has used so far (Linux
    /proc)."""
    stat = Path(f"/proc/{pid}/stat" if task is None else f"/proc/{pid}/task/{task}/stat")
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def train_default_model(model_dir: Path) -> Path:
    """A small MLP-M on the synthetic dataset (once; reused when the folder exists)."""
    if (model_dir / "config.json").is_file():
        return model_dir
    from mmintent.data.sources.synthetic import write_synthetic_dataset
    from mmintent.training.training import train

    print(f"training a small mlp-m into {model_dir} ...", flush=True)
    data = write_synthetic_dataset(model_dir.parent / (model_dir.name + "-data"),
                                   annotations=(60, 15, 1), seed=0)
    train("mlp-m", data, model_dir, seed=0, epochs=20, progress=False,
          overrides={"training": {"optimizer": "adam", "learning_rate": 0.01}})
    return model_dir


class Connection:
    """One keep-alive HTTP/1.1 connection that POSTs JSON and reads the answer."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None
        self.headers: dict[str, str] = {}

    async def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(HOST, self.port)
        head = (f"POST {path} HTTP/1.1\r\nHost: {HOST}:{self.port}\r\n"
                f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n")
        self.writer.write(head.encode() + body)
        await self.writer.drain()
        status_line = await self.reader.readline()
        status = int(status_line.split()[1])
        self.headers = {}  # the last answer's headers, names in lower case
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode().partition(":")
            self.headers[name.strip().lower()] = value.strip()
        return status, await self.reader.readexactly(int(self.headers.get("content-length", 0)))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def run_level(port: int, clients: int, max_requests: int, max_seconds: float,
                    bodies: list[bytes], intents: set[str]) -> dict:
    latencies: list[float] = []
    errors = 0
    issued = 0
    deadline = time.perf_counter() + max_seconds

    async def client(index: int) -> None:
        nonlocal errors, issued
        connection = Connection(port)
        try:
            while issued < max_requests and time.perf_counter() < deadline:
                body = bodies[(issued + index) % len(bodies)]
                issued += 1
                start = time.perf_counter()
                try:
                    status, answer = await connection.post("/parse", body)
                    ok = status == 200 and json.loads(answer)["intent"]["name"] in intents
                except (OSError, ValueError, KeyError, asyncio.IncompleteReadError):
                    ok = False
                    connection.close()
                    connection = Connection(port)
                latencies.append(time.perf_counter() - start)
                errors += not ok
        finally:
            connection.close()

    began = time.perf_counter()
    await asyncio.gather(*(client(i) for i in range(clients)))
    elapsed = time.perf_counter() - began
    ordered = sorted(latencies)

    def quantile(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1000.0

    return {"clients": clients, "requests": len(ordered), "errors": errors,
            "seconds": elapsed, "throughput": len(ordered) / elapsed,
            "p50_ms": quantile(0.50), "p99_ms": quantile(0.99), "max_ms": ordered[-1] * 1000}


def wait_healthy(port: int, process: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"the server exited with {process.returncode} during start-up")
        try:
            with socket.create_connection((HOST, port), timeout=1.0) as sock:
                sock.sendall(f"GET /health HTTP/1.1\r\nHost: {HOST}\r\n"
                             f"Connection: close\r\n\r\n".encode())
                if b" 200 " in sock.recv(1024):
                    return
        except OSError:
            pass
        time.sleep(0.2)
    raise SystemExit("the server did not become healthy")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=None,
                        help=f"model folder (default: train a small mlp-m into "
                             f"{DEFAULT_MODEL_DIR} once)")
    parser.add_argument("--clients", default="1,8,32", help="concurrency levels (default 1,8,32)")
    parser.add_argument("--requests", type=int, default=3000,
                        help="requests per level at most (default 3000)")
    parser.add_argument("--seconds", type=float, default=30.0,
                        help="seconds per level at most (default 30)")
    parser.add_argument("--warmup", type=int, default=3000,
                        help="warm-up requests, at the highest concurrency (default 3000)")
    parser.add_argument("--rooms", type=Path, default=None, metavar="DATA",
                        help="send test rows of this prepared dataset in their real rooms "
                             "instead of the built-in two-object scenes")
    parser.add_argument("--workers", type=int, default=1,
                        help="the server's worker processes (serve --workers, default 1)")
    parser.add_argument("--log", type=Path, default=Path("runs/bench-serve/server.log"),
                        help="where the server's output goes")
    args = parser.parse_args(argv)

    model_dir = args.model or train_default_model(DEFAULT_MODEL_DIR)
    config = json.loads((model_dir / "config.json").read_text())
    levels = [int(c) for c in args.clients.split(",")]
    port = free_port()
    args.log.parent.mkdir(parents=True, exist_ok=True)
    with args.log.open("w") as log:
        server = subprocess.Popen(
            [sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir),
             "--host", HOST, "--port", str(port), "--workers", str(args.workers)],
            stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_healthy(port, server)
        from mmintent.core.intents import INTENTS, OUT_OF_SCOPE
        from mmintent.scope.decisions import FALLBACK_INTENT, STOP_INTENT

        bodies = room_bodies(args.rooms) if args.rooms else request_bodies()
        intents = set(INTENTS) | {FALLBACK_INTENT, OUT_OF_SCOPE, STOP_INTENT}
        memory = "RSS" if args.workers == 1 else "PSS"
        print(f"model: {config['model']} from {model_dir}; server pid {server.pid} on "
              f"{HOST}:{port}, {args.workers} worker process(es); {os.cpu_count()} CPUs; "
              f"load average {os.getloadavg()[0]:.2f}")
        rss_start = memory_mib(server.pid)
        # warm up at the highest concurrency, so that the batch shapes (and the caches that
        # come with them) of every level have been seen before memory is compared
        warm = asyncio.run(run_level(port, max(levels), args.warmup, 60.0, bodies, intents))
        rss_warm = memory_mib(server.pid)
        print(f"server {memory}: {rss_start:.1f} MiB at start, {rss_warm:.1f} MiB after "
              f"{warm['requests']} warm-up requests ({warm['errors']} errors)")
        # CPU ms/req: the whole server's; of it, loop: its main threads' (uvicorn's event
        # loops: HTTP, validation, JSON, scheduling), the rest being the model threads'.
        # Memory: RSS of one process; with workers, the sum of their PSS (shared pages once).
        print(f"{'clients':>7} {'requests':>8} {'errors':>6} {'p50 ms':>7} {'p99 ms':>7} "
              f"{'max ms':>7} {'req/s':>7} {'CPU ms/req':>10} {'loop':>5} "
              f"{memory + ' before':>10} {memory + ' after':>9}")
        for clients in levels:
            before, cpu_before = memory_mib(server.pid), tree_cpu_seconds(server.pid)
            loop_before = tree_cpu_seconds(server.pid, main_threads=True)
            result = asyncio.run(run_level(port, clients, args.requests, args.seconds,
                                           bodies, intents))
            after = memory_mib(server.pid)
            cpu_ms = 1000.0 * (tree_cpu_seconds(server.pid) - cpu_before) / result["requests"]
            loop_ms = 1000.0 * (tree_cpu_seconds(server.pid, main_threads=True)
                                - loop_before) / result["requests"]
            print(f"{clients:>7d} {result['requests']:>8d} {result['errors']:>6d} "
                  f"{result['p50_ms']:>7.2f} {result['p99_ms']:>7.2f} {result['max_ms']:>7.2f} "
                  f"{result['throughput']:>7.0f} {cpu_ms:>10.2f} {loop_ms:>5.2f} "
                  f"{before:>9.1f}M {after:>8.1f}M", flush=True)
        print(f"server {memory}: {rss_warm:.1f} MiB after warm-up, "
              f"{memory_mib(server.pid):.1f} MiB at "
              f"the end (load average now {os.getloadavg()[0]:.2f})")
    finally:
        server.terminate()
        server.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
