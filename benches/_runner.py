"""``python -m benches [--quick] [--only NAME] [--out DIR]``: run the benches, print tables.

Each bench writes ``<name>.json`` (for scripts), ``<name>.md`` (for people) and PNG figures.
"""

import argparse
import importlib
import sys
import time

from tqdm import tqdm

from benches._report import write_outputs

# Bench name -> module; each module has ``Config`` and ``run(config) -> BenchOutput``.
BENCHES = {
    "analog": "benches.analog",
    "odometry": "benches.odometry",
    "digital": "benches.digital",
    "spice": "benches.spice",
    "throughput": "benches.throughput",
    "ekf": "benches.ekf",
    "energy_snr": "benches.energy_snr",  # the main table; NEEDS odometry and ekf
}


def plan(names):
    """The benches to run, in order: each after the benches its module ``NEEDS`` (a summary
    bench takes their results of the same run, so they are added when not asked for)."""
    order = []

    def add(name):
        if name in order:
            return
        for need in getattr(importlib.import_module(BENCHES[name]), "NEEDS", ()):
            add(need)
        order.append(name)

    for name in names:
        add(name)
    return order


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benches", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="CI-sized run (minutes)")
    parser.add_argument("--only", choices=sorted(BENCHES), action="append", help="run one bench")
    parser.add_argument("--out", default="results", help="output folder (default: results)")
    args = parser.parse_args(argv)

    names = plan(args.only or list(BENCHES))
    done = {}
    for name in tqdm(names, desc="benches", unit="bench", file=sys.stderr):
        module = importlib.import_module(BENCHES[name])
        config = module.Config.quick() if args.quick else module.Config.full()
        start = time.perf_counter()
        needs = getattr(module, "NEEDS", ())
        if needs:
            output = module.run(config, {n: done[n] for n in needs})
        else:
            output = module.run(config)
        done[name] = {"config": config, "data": output.data}
        output.data.setdefault("meta", {})
        output.data["meta"].update(
            {"quick": args.quick, "wall_s": time.perf_counter() - start, "config": repr(config)}
        )
        paths = write_outputs(name, output, args.out)
        tqdm.write("")
        for table in output.tables:
            tqdm.write(table.text() + "\n")
        tqdm.write(f"[{name}] wrote " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
