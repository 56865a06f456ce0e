"""``python -m benches [--quick] [--only NAME] [--out DIR] [--jobs N]``: run the benches,
print tables.

Each bench writes ``<name>.json`` (for scripts), ``<name>.md`` (for people) and PNG figures.
Benches run side by side in ``--jobs`` worker processes (most of a bench's time is XLA
compiling, one core per program), in an order that honours what each module ``NEEDS``. A
bench that times something wraps its timing in :func:`benches._machine.exclusive`: the
other benches are paused meanwhile (POSIX; elsewhere it waits for them to finish).
"""

import argparse
import importlib
import json
import multiprocessing
import os
import signal
import sys
import time
import traceback
from multiprocessing.connection import wait

from tqdm import tqdm

from benches import _machine
from benches._report import to_jsonable, write_outputs

# Bench name -> module; each module has ``Config`` and ``run(config) -> BenchOutput``. Listed
# longest first, so that side by side the long ones start early.
BENCHES = {
    "throughput": "benches.throughput",  # times with the machine to itself (exclusive)
    "ekf": "benches.ekf",
    "odometry": "benches.odometry",  # NEEDS throughput (its cost figures)
    "analog": "benches.analog",
    "spice": "benches.spice",
    "digital": "benches.digital",
    "energy_snr": "benches.energy_snr",  # the main table; NEEDS odometry and ekf
}


def _module(name):
    return importlib.import_module(BENCHES[name])


def needs(name):
    return tuple(getattr(_module(name), "NEEDS", ()))


def plan(names):
    """The benches to run, in order: each after the benches its module ``NEEDS`` (a summary
    bench takes their results of the same run, so they are added when not asked for)."""
    order = []

    def add(name):
        if name in order:
            return
        for need in needs(name):
            add(need)
        order.append(name)

    for name in names:
        add(name)
    return order


def next_to_start(pending, finished, running, jobs):
    """The benches of ``pending`` (in plan order) to start now: those whose needs are
    ``finished``, up to ``jobs`` running at once."""
    ready = [n for n in pending if all(d in finished for d in needs(n))]
    return ready[: max(jobs - len(running), 0)]


def run_bench(module_name, name, quick, inputs, out_dir):
    """Run one bench (in a worker) and write its files; what the parent prints and passes
    on. ``inputs``: the results of what it ``NEEDS``."""
    module = importlib.import_module(module_name)
    config = module.Config.quick() if quick else module.Config.full()
    start = time.perf_counter()
    output = module.run(config, inputs) if getattr(module, "NEEDS", ()) else module.run(config)
    output.data.setdefault("meta", {})
    output.data["meta"].update(
        {"quick": quick, "wall_s": time.perf_counter() - start, "config": repr(config)}
    )
    paths = write_outputs(name, output, out_dir)
    return {
        "config": config,
        "data": output.data,
        "tables": [t.text() for t in output.tables],
        "paths": [str(p) for p in paths],
    }


def _report(name, result):
    tqdm.write("")
    for text in result["tables"]:
        tqdm.write(text + "\n")
    meta = result["data"]["meta"]
    paused = f" ({meta['paused_s']:.0f} s of it paused)" if meta.get("paused_s") else ""
    tqdm.write(f"[{name}] {meta['wall_s']:.0f} s{paused}; wrote " + ", ".join(result["paths"]))


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benches", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="CI-sized run (minutes)")
    parser.add_argument("--only", choices=sorted(BENCHES), action="append", help="run one bench")
    parser.add_argument("--out", default="results", help="output folder (default: results)")
    parser.add_argument(
        "--jobs",
        type=int,
        default=min(os.cpu_count() or 1, 4),
        help="benches run at once, one worker process each (default: cores, at most 4)",
    )
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1; got {args.jobs}")

    pending = plan(args.only or list(BENCHES))
    finished = {}
    bar = tqdm(total=len(pending), desc="benches", unit="bench", file=sys.stderr)

    def inputs(name):
        return {
            n: {"config": finished[n]["config"], "data": finished[n]["data"]} for n in needs(name)
        }

    if args.jobs == 1:
        for name in pending:
            bar.set_postfix_str(name)
            finished[name] = run_bench(BENCHES[name], name, args.quick, inputs(name), args.out)
            _report(name, finished[name])
            bar.update()
        bar.close()
        return 0
    # Worker processes are spawned, not forked: JAX's threads do not survive a fork. Each
    # runs one bench after another (an interpreter start and JAX's warm-up, once per worker).
    context = multiprocessing.get_context("spawn")
    workers = [_Worker.start(context) for _ in range(min(args.jobs, len(pending)))]
    try:
        while pending or any(w.bench for w in workers):
            busy = [w for w in workers if w.bench]
            if not any(w.wants_machine or w.holds_machine for w in busy):
                running = [w.bench for w in busy]
                idle = [w for w in workers if not w.bench]
                for name, worker in zip(
                    next_to_start(pending, finished, running, args.jobs), idle, strict=False
                ):
                    pending.remove(name)
                    worker.run(name, (BENCHES[name], name, args.quick, inputs(name), args.out))
            busy = [w for w in workers if w.bench]
            bar.set_postfix_str(", ".join(w.bench for w in busy))
            by_conn = {w.conn: w for w in busy}
            for conn in wait(list(by_conn)):
                worker = by_conn[conn]
                kind, payload = worker.receive()
                if kind == "exclusive":
                    worker.wants_machine = True
                elif kind == "shared":
                    worker.holds_machine = False
                    for other in workers:
                        other.resume()
                elif kind == "done":
                    name = worker.finish()
                    finished[name] = _with_pause(payload, worker.paused_s)
                    _report(name, finished[name])
                    bar.update()
                else:
                    raise RuntimeError(f"bench {worker.bench} failed:\n{payload}")
            _grant_machine([w for w in workers if w.bench])
    finally:
        for worker in workers:
            worker.stop()
    bar.close()
    return 0


def _worker_main(conn):
    """A worker process: benches run one by one as the runner sends them, each result sent
    back over ``conn``; ``None`` ends it."""
    if hasattr(os, "setpgid"):
        os.setpgid(0, 0)  # its own process group: a pause reaches its children (ngspice)
    _machine.connect(conn)
    while (job := conn.recv()) is not None:
        try:
            result = run_bench(*job)
        except BaseException:
            conn.send(("failed", traceback.format_exc()))
        else:
            conn.send(("done", result))
    conn.close()


CAN_PAUSE = hasattr(signal, "SIGSTOP") and hasattr(os, "killpg")


class _Worker:
    """One worker process, its connection, the bench it runs and its share of the machine."""

    def __init__(self, process, conn):
        self.process, self.conn = process, conn
        self.bench = None
        self.wants_machine = self.holds_machine = False
        self.paused_since, self.paused_s = None, 0.0

    @classmethod
    def start(cls, context):
        ours, theirs = context.Pipe()
        process = context.Process(target=_worker_main, args=(theirs,), name="bench worker")
        process.start()
        theirs.close()
        return cls(process, ours)

    def run(self, name, job):
        self.bench, self.paused_s = name, 0.0
        self.conn.send(job)

    def finish(self):
        """The bench it ran (now done); the worker is free again."""
        name, self.bench = self.bench, None
        self.wants_machine = self.holds_machine = False
        return name

    def receive(self):
        try:
            return self.conn.recv()
        except EOFError:
            self.process.join()
            return "failed", f"its worker process exited with code {self.process.exitcode}"

    def _signal(self, sig):
        try:
            os.killpg(self.process.pid, sig)
        except (ProcessLookupError, PermissionError):  # not yet its own group leader
            os.kill(self.process.pid, sig)

    def pause(self):
        if self.paused_since is None:
            self._signal(signal.SIGSTOP)
            self.paused_since = time.perf_counter()

    def resume(self):
        if self.paused_since is not None:
            self._signal(signal.SIGCONT)
            self.paused_s += time.perf_counter() - self.paused_since
            self.paused_since = None

    def stop(self):
        """End the worker: asked to when idle, terminated when it still runs a bench."""
        self.resume()
        if self.process.is_alive():
            if self.bench is None:
                try:
                    self.conn.send(None)
                except OSError:
                    pass
                self.process.join(timeout=10)
            if self.process.is_alive():
                self.process.terminate()
        self.process.join()
        self.conn.close()


def _grant_machine(busy):
    """Give the machine to the first bench that asked for it, once no bench holds it: every
    other running bench paused (or, where processes cannot be paused, finished)."""
    if any(w.holds_machine for w in busy):
        return
    asking = next((w for w in busy if w.wants_machine), None)
    others = [w for w in busy if w is not asking]
    if asking is None or (others and not CAN_PAUSE):
        return
    for other in others:
        other.pause()
    asking.wants_machine, asking.holds_machine = False, True
    asking.conn.send("granted")


def _with_pause(result, paused_s):
    """``result`` with the time its bench spent paused in its meta (and its JSON file)."""
    result["data"]["meta"]["paused_s"] = paused_s
    for path in result["paths"]:
        if path.endswith(".json"):
            with open(path, "w") as f:
                f.write(json.dumps(to_jsonable(result["data"]), indent=2) + "\n")
    return result
