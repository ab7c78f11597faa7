#!/usr/bin/env python3
"""Print the sdcc flags that the PIL harness (tools/pil/harness/run.py) compiles the
generated laws with, so that `make -C firmware pic` builds them the same way (the harness
checks those objects bit for bit against gcc on gpsim).

  pil_flags.py cflags   SDCC_FLAGS of the harness (-mpic16 --use-non-free ...), no device
  pil_flags.py law      what the harness adds for the law: -I tools/pil and MUL_DEFINE

Read from the harness's source with ast (literals only: nothing is imported or run), one
shell word per flag, quoted for make's $(shell ...) and the recipe's shell.
"""
import ast
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RUN = ROOT / "tools/pil/harness/run.py"


def harness_constants() -> dict:
    out = {}
    for node in ast.parse(RUN.read_text()).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return out


def main() -> int:
    what = sys.argv[1] if len(sys.argv) > 1 else "cflags"
    c = harness_constants()
    if "SDCC_FLAGS" not in c or "MUL_DEFINE" not in c:
        print(f"pil_flags: SDCC_FLAGS / MUL_DEFINE not found in {RUN}", file=sys.stderr)
        return 1
    if what == "cflags":
        flags = list(c["SDCC_FLAGS"])
    elif what == "law":
        # the harness: sdcc SDCC_FLAGS + extra(MUL_DEFINE) -p... -I{PIL} -I{gen}
        flags = [f"-I{ROOT / 'tools/pil'}", c["MUL_DEFINE"]]
    else:
        print(f"pil_flags: unknown {what!r} (cflags, law)", file=sys.stderr)
        return 1
    print(" ".join(shlex.quote(f) for f in flags))
    return 0


if __name__ == "__main__":
    sys.exit(main())
