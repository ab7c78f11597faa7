"""python -m wmrio readme [--check]: render the README's contract section from the paper
robot's generated/paper/contract.json (between the contract markers)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .contract import ContractError, load_contract
from .render import write_text

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- contract: rendered from generated/paper/contract.json by `python -m wmrio readme` -->"
END = "<!-- contract: end -->"


def contract_block(gen_dir: Path) -> str:
    """The README's function table: one row per generated function of the contract."""
    c = load_contract(gen_dir)
    rows = ["| function | inputs -> outputs | rate | code |", "|---|---|---|---|"]
    for f in c.functions.values():
        ins = ", ".join(f"`{a.name}[{a.size}]`" for a in f.inputs)
        outs = ", ".join(f"`{a.name}[{a.size}]`" for a in f.outputs)
        hz = c.rates_hz.get(f.rate)
        rate = f"{f.rate} ({hz:g} Hz)" if hz else f.rate
        code = "CasADi twin + fixed-point C `wmr_" + f.name + "`" if f.fixed_point else "CasADi twin"
        rows.append(f"| `{f.name}` | {ins} -> {outs} | {rate} | {code} |")
    return "\n".join(rows) + "\n"


def render_readme(text: str, block: str) -> str:
    """`text` with the part between the markers replaced by `block`."""
    if BEGIN not in text or END not in text:
        raise ContractError("README.md: contract markers not found")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{block}{END}{tail}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wmrio", description=__doc__)
    ap.add_argument("what", choices=["readme"])
    ap.add_argument("--check", action="store_true", help="exit 1 if README.md is stale")
    a = ap.parse_args(argv)
    readme = ROOT / "README.md"
    try:
        old = readme.read_text(encoding="utf-8")
        new = render_readme(old, contract_block(ROOT / "generated" / "paper"))
    except (OSError, ContractError) as e:
        print(f"wmrio: {e}", file=sys.stderr)
        return 2
    if a.check:
        if new != old:
            print("wmrio: README.md's contract section is stale; run: python -m wmrio readme",
                  file=sys.stderr)
            return 1
        return 0
    write_text(readme, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
