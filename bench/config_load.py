"""Loading a scenario with a long ``faults:`` schedule (issue 25 item 3: 20,000 entries took
52 s, the file parsed four times by the pure-Python YAML loader).

    .venv/bin/python bench/config_load.py [--entries 20000] [--repeat 3]

Writes bench/results/config_load.json: seconds per load (best and median of the repeats) and
per entry, and how many times the file was parsed.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import _results  # noqa: E402
from crane_brake_sim.model import parameters as P  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--entries", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "faults.yaml"
        path.write_text("faults:\n" + "".join(
            f"  - at_s: {0.001 * i:.3f}\n    brake: brake4\n    capacity_factor: 0.5\n"
            for i in range(args.entries)))
        parses = []
        real = P.load_yaml_text
        P.load_yaml_text = lambda text, p: parses.append(p) or real(text, p)
        times = []
        for _ in range(args.repeat):
            P._TREES.clear()                   # each load from the file, as a new process
            parses.clear()
            t0 = time.perf_counter()
            config = P.load_config(path)
            times.append(time.perf_counter() - t0)
        assert len(config.faults) == args.entries
    result = {"benchmark": "config_load", "entries": args.entries, "repeat": args.repeat,
              "load_s_best": round(min(times), 3), "load_s_median": round(statistics.median(times), 3),
              "ms_per_entry_best": round(1e3 * min(times) / args.entries, 4),
              "parses_of_the_file_per_load": sum(1 for p in parses if Path(p) == path),
              "libyaml": P._LOADER.__name__ != "_StrictLoader",
              "before (issue 25)": "52 s for 20,000 entries (2.6 ms an entry), 4 parses"}
    print(result)
    _results.write("config_load", result)


if __name__ == "__main__":
    main()
