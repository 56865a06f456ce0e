"""``python -m benches [--quick] [--only NAME] [--out DIR] [--jobs N]``: run the benches,
print tables.

Each bench writes ``<name>.json`` (for scripts), ``<name>.md`` (for people) and PNG figures.
Benches run side by side in ``--jobs`` worker processes (most of a bench's time is XLA
compiling, one core per program), in an order that honours what each module ``NEEDS``. A
module that sets ``TIMED = True`` reports timings, so it runs with the machine to itself.
"""

import argparse
import importlib
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from tqdm import tqdm

from benches._report import write_outputs

# Bench name -> module; each module has ``Config`` and ``run(config) -> BenchOutput``. Listed
# longest first, so that side by side the long ones start early.
BENCHES = {
    "throughput": "benches.throughput",  # TIMED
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


def timed(name):
    return bool(getattr(_module(name), "TIMED", False))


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
    ``finished``, up to ``jobs`` running at once; a timed bench only on an idle machine,
    and nothing beside it. Idle, a ready timed bench goes first."""
    if any(timed(n) for n in running):
        return []
    ready = [n for n in pending if all(d in finished for d in needs(n))]
    if not running:
        first_timed = next((n for n in ready if timed(n)), None)
        if first_timed is not None:
            return [first_timed]
    untimed = [n for n in ready if not timed(n)]
    return untimed[: max(jobs - len(running), 0)]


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
    wall = result["data"]["meta"]["wall_s"]
    tqdm.write(f"[{name}] {wall:.0f} s; wrote " + ", ".join(result["paths"]))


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
    # Worker processes are spawned, not forked: JAX's threads do not survive a fork.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
        running = {}
        while pending or running:
            for name in next_to_start(pending, finished, list(running.values()), args.jobs):
                pending.remove(name)
                job = (BENCHES[name], name, args.quick, inputs(name), args.out)
                running[pool.submit(run_bench, *job)] = name
            bar.set_postfix_str(", ".join(running.values()))
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                name = running.pop(future)
                try:
                    finished[name] = future.result()
                except BaseException:
                    pool.shutdown(cancel_futures=True)
                    raise
                _report(name, finished[name])
                bar.update()
    bar.close()
    return 0
