"""Run all benchmarks (or those named on the command line) and print their tables.

python -m bench            # every bench/bench_*.py
python -m bench parse      # only bench_parse.py
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import time
from pathlib import Path


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def main(argv: list[str]) -> int:
    names = argv or sorted(p.stem[6:] for p in Path(__file__).parent.glob("bench_*.py"))
    print(f"# somtrack benchmarks — {time.strftime('%Y-%m-%d')} — {machine()}\n")
    for name in names:
        module = importlib.import_module(f"bench.bench_{name}")
        t0 = time.perf_counter()
        module.main()
        print(f"\n({name}: {time.perf_counter() - t0:.1f} s)\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
