"""make bench: run every bench/bench_*.py main() (or those named on the command line).

Each writes bench/results/<name>.json; the README quotes those files.
"""

import importlib
import sys
from pathlib import Path

names = sys.argv[1:] or sorted(p.stem[len("bench_"):] for p in Path(__file__).parent.glob("bench_*.py"))
for name in names:
    print(f"== bench {name}", flush=True)
    importlib.import_module(f"bench.bench_{name.replace('-', '_')}").main()   # B=pil-loop
