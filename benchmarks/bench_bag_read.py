"""
Reading speed of the reference bags: hyst_lab.bag.open_bag against rosbags' AnyReader.

Each reader opens the bag and deserializes every message; every measurement runs in a fresh
process (imports excluded, typestore creation and code generation included), the two readers
alternating; the script prints the median and the minimum of ``--repeat`` runs per bag and
reader (on a loaded machine the minimum is the steadier figure).
Run: ``source scripts/env.sh && python benchmarks/bench_bag_read.py``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import subprocess
import sys

REFERENCE = Path(__file__).resolve().parents[1] / 'bags' / 'reference'

_CODE = {
    'hyst_lab.bag': """
import time
from pathlib import Path
from hyst_lab.bag import open_bag
t = time.perf_counter()
n = sum(1 for m in open_bag(Path({path!r})).messages() if m.msg is not None)
print(n, time.perf_counter() - t)
""",
    'rosbags AnyReader': """
import time
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
t = time.perf_counter()
with AnyReader([Path({path!r})], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
    n = sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None)
print(n, time.perf_counter() - t)
""",
}


def measure(reader: str, bag: Path) -> tuple[int, float]:
    """Return (messages, seconds) of one read of ``bag`` in a fresh process."""
    out = subprocess.run(
        [sys.executable, '-c', _CODE[reader].format(path=str(bag))],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    return int(out[0]), float(out[1])


def main() -> int:
    """Measure and print the table (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    results = []
    for bag in sorted(p for p in REFERENCE.iterdir() if (p / 'metadata.yaml').is_file()):
        times: dict[str, list[float]] = {name: [] for name in _CODE}
        counts = {}
        for _ in range(args.repeat):
            for name in _CODE:
                counts[name], seconds = measure(name, bag)
                times[name].append(seconds)
        assert len(set(counts.values())) == 1, counts
        row = {'bag': bag.name, 'messages': counts['hyst_lab.bag']}
        row.update({name: statistics.median(ts) for name, ts in times.items()})
        row.update({f'{name} min': min(ts) for name, ts in times.items()})
        results.append(row)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for row in results:
            print(
                f'{row["bag"]}: {row["messages"]} messages, median (min) of {args.repeat}: '
                + ', '.join(
                    f'{name} {row[name]:.3f} s ({row[name + " min"]:.3f} s)' for name in _CODE
                )
            )
    return 0


if __name__ == '__main__':
    sys.exit(main())
