"""Time and quality of the automatic layout (`sim/geometry/autolayout.py`) against node count.

    python benchmarks/bench_autolayout.py [--seeds N]

Lays out the seeded random planar topologies of tests/sim/geometry/test_autolayout.py, grouped by node count,
and prints per group: layouts tried, refusals (MemoGuardError: no candidate drawing satisfied the
geometry), median seconds per produced layout and the median / max corridor length (centre to centre, metres);
then the refusals by reason. Every produced layout is checked with the tests' independent `assert_valid`
(an AssertionError stops the run).
"""

from __future__ import annotations

import argparse
import collections
import re
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim" / "geometry"))

from test_autolayout import assert_valid, topology  # noqa: E402

from memoguard.errors import MemoGuardError  # noqa: E402
from memoguard.sim.geometry.autolayout import LayoutConfig, generate_layout  # noqa: E402

BINS = ((5, 10), (11, 20), (21, 30), (31, 40))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=240)
    args = parser.parse_args()
    config = LayoutConfig()
    rows: dict[tuple[int, int], list[tuple[float, float, float] | None]] = {b: [] for b in BINS}
    reasons: collections.Counter[str] = collections.Counter()
    for seed in range(args.seeds):
        g = topology(seed)
        start = time.perf_counter()
        try:
            layout = generate_layout(sorted(g.nodes), sorted(g.edges), config=config)
        except MemoGuardError as refusal:
            result = None
            reasons[re.sub(r"[^\s,]*\d[^\s,]*", "#", str(refusal))] += 1  # names and numbers vary, the reason not
        else:
            assert_valid(layout, g)  # a layout it produces must be valid: an AssertionError stops the run
            lengths = [c.length_m for c in layout.corridors]
            result = (time.perf_counter() - start, statistics.median(lengths), max(lengths))
        rows[next(b for b in BINS if b[0] <= g.number_of_nodes() <= b[1])].append(result)
    print("nodes   layouts refused  s/layout  median m  max m   (every produced layout valid)")
    for (lo, hi), results in rows.items():
        ok = [r for r in results if r is not None]
        if ok:
            print(f"{lo:>2}-{hi:<4} {len(results):>8} {len(results) - len(ok):>7} {statistics.median(r[0] for r in ok):>9.2f}"
                  f" {statistics.median(r[1] for r in ok):>9.1f} {max(r[2] for r in ok):>6.1f}")
    for reason, count in reasons.most_common():
        print(f"{count:>4} refused: {reason}")


if __name__ == "__main__":
    main()
