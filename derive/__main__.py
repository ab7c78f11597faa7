"""python -m derive ROBOT.toml --out DIR: derive, check, and write the CasADi twins and report."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

from wmrio import render
from wmrio.contract import ContractError, load_contract, signatures

from . import cli
from .robot import load_robot

REPO_ROOT = Path(__file__).resolve().parents[1]

DESCRIPTION = """\
Derive the model and controllers of a differential-drive robot with a passive caster from
its constraint equations (paper eqs. 1a-2c), check every step symbolically, and write:

  DIR/casadi/<name>.casadi  CasADi SX functions (Function.save), robot numbers substituted,
                            state x = [x, y, phi, eta1, eta2] (eta1 forward speed along
                            (-sin phi, cos phi), eta2 = phi_dot), tau = [tau_R, tau_L]
  DIR/contract.json         every generated function: argument shapes, rate (wmrio.contract)
  DIR/derivation.md         the derivation report, with "Differences from the paper"
  DIR/robot.json            the validated robot description

The generated functions (from {contract}):
{functions}
Files are written atomically; other contents of DIR (e.g. DIR/c/) are left alone.
Exit status: 0 on success; 2 for bad input (robot file, a value outside its range,
flag, DIR not writable); 3 if a symbolic check fails; 1 with --check when DIR differs
from a fresh derivation, or for an internal error (one line that says so).
"""


def description() -> str:
    """DESCRIPTION with the function list rendered from the checked-in paper contract."""
    gen = REPO_ROOT / "generated" / "paper"
    try:
        fl = "".join(f"  {line}\n" for line in signatures(load_contract(gen)).splitlines())
    except ContractError as e:
        fl = f"  (not available: {e})\n"
    return DESCRIPTION.format(contract=(gen / "contract.json").relative_to(REPO_ROOT), functions=fl)


def build(robot_path: str, out: Path) -> None:
    """Derive for one robot file and write casadi/, derivation.md and robot.json into out."""
    from .emit_casadi import write_casadi
    from .functions import contract, derive_all, generated_functions
    from .report import render_report

    robot = load_robot(robot_path)
    funcs = generated_functions(robot)
    out.mkdir(parents=True, exist_ok=True)
    write_casadi(funcs, out / "casadi")
    (out / "contract.json").write_text(
        json.dumps(contract(robot, funcs, command_for(robot_path)), indent=1) + "\n", encoding="utf-8")
    desc = {"name": robot.name, "robot": robot.robot, "motor": robot.motor, "limits": robot.limits,
            "rates": robot.rates, "gains": robot.gains}
    if getattr(robot, "wheels", None):   # a wheel list: the general derivation's report
        from .general_report import render_general_report
        report = render_general_report(robot)
        desc.update(wheels=[w.as_json() for w in robot.wheels],
                    output={k: [float(e) for e in v] if k == "point" else v for k, v in robot.output.items()})
    else:
        report = render_report(derive_all(), robot)
    (out / "derivation.md").write_text(report, encoding="utf-8")
    (out / "robot.json").write_text(json.dumps(desc, indent=2, sort_keys=True) + "\n", encoding="utf-8")


OUTPUTS = ("casadi", "contract.json", "derivation.md", "robot.json")


def command_for(robot_path) -> str:
    """The command named in contract.json (independent of --out and of the cwd)."""
    return render.command_for("derive", robot_path, REPO_ROOT)


def _differs(a: Path, b: Path) -> list[str]:
    """Relative paths that differ between two output folders (only the OUTPUTS entries)."""
    names = set()
    for root in (a, b):
        for o in OUTPUTS:
            p = root / o
            names |= {str(f.relative_to(root)) for f in ([p] if p.is_file() else p.rglob("*") if p.exists() else [])}
    return sorted(n for n in names if not ((a / n).is_file() and (b / n).is_file()
                                           and (a / n).read_bytes() == (b / n).read_bytes()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive", description=description(),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", metavar="ROBOT.toml", help="robot description (see robots/paper.toml)")
    ap.add_argument("--out", metavar="DIR", required=True, type=Path, help="output folder")
    ap.add_argument("--check", action="store_true",
                    help="do not write; exit 1 if DIR differs from a fresh derivation")
    a = ap.parse_args(argv)
    return cli.run("derive", lambda: _main(a))


def _main(a) -> int:
    """Validate, probe the output folder, derive into a temporary folder, then move it in."""
    load_robot(a.robot)                           # bad input is refused before anything else
    tmp_dir = None if a.check else cli.staging_dir(a.out)
    with tempfile.TemporaryDirectory(prefix=".derive-", dir=tmp_dir) as tmp:
        tmp = Path(tmp)
        build(a.robot, tmp)
        if a.check:
            diff = _differs(tmp, a.out)
            if diff:
                print(f"derive: {a.out} is stale ({', '.join(diff[:5])}); run: python -m derive "
                      f"{a.robot} --out {a.out}", file=sys.stderr)
                return 1
            return 0
        try:
            a.out.mkdir(parents=True, exist_ok=True)
            for o in OUTPUTS:          # replace each output whole: no stale or half-written files
                dst = a.out / o
                if dst.is_dir():
                    old = a.out / f".{o}.old"
                    dst.rename(old)
                    (tmp / o).rename(dst)
                    shutil.rmtree(old)
                else:
                    (tmp / o).replace(dst)
        except OSError as e:
            raise cli.OutputError(f"{a.out}: cannot write: {e.strerror or e}") from None
    print(f"derive: wrote {a.out}/casadi, {a.out}/contract.json, {a.out}/derivation.md, {a.out}/robot.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
