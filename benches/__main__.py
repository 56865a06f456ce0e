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
}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benches", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="CI-sized run (minutes)")
    parser.add_argument("--only", choices=sorted(BENCHES), action="append", help="run one bench")
    parser.add_argument("--out", default="results", help="output folder (default: results)")
    args = parser.parse_args(argv)

    names = args.only or list(BENCHES)
    for name in tqdm(names, desc="benches", unit="bench", file=sys.stderr):
        module = importlib.import_module(BENCHES[name])
        config = module.Config.quick() if args.quick else module.Config.full()
        start = time.perf_counter()
        output = module.run(config)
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
