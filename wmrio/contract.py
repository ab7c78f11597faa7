"""The one reader of ``generated/<robot>/contract.json`` and ``generated/<robot>/c/manifest.json``.

``contract.json`` (written by ``python -m derive``) lists every generated function: its
inputs and outputs with their shapes, and the rate it runs at. ``manifest.json`` (written by
``python -m derive.fixedpoint``) adds, for the fixed-point functions, the C type, the Q
format and the exact integer range of every element (``int_min``/``int_max``) and the
proven error bound of every output. Consumers take the integer bounds from the manifest as
written; nothing here rebuilds them from the float ``min``/``max``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

CONTRACT_FILE = "contract.json"
MANIFEST_FILE = "manifest.json"

#: C type -> (bytes, smallest, largest)
CTYPES = {"int16_t": (2, -(1 << 15), (1 << 15) - 1), "int32_t": (4, -(1 << 31), (1 << 31) - 1)}


class ContractError(ValueError):
    """generated/ is missing, stale or inconsistent; the message is one line naming the file."""


# ----------------------------------------------------------------------------- contract
@dataclass(frozen=True)
class ArgSpec:
    """One argument of a generated function: name and number of elements."""

    name: str
    size: int
    doc: str = ""


@dataclass(frozen=True)
class FunctionSpec:
    """One generated function of the contract."""

    name: str
    doc: str
    rate: str
    fixed_point: bool
    inputs: tuple[ArgSpec, ...]
    outputs: tuple[ArgSpec, ...]
    matrix: tuple | None = None   # constant matrix of a linear one-input function (eq. 12)

    @property
    def sizes(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(input sizes, output sizes), in argument order."""
        return tuple(a.size for a in self.inputs), tuple(a.size for a in self.outputs)

    def signature(self) -> str:
        """``name(a[n], ...) -> b[m], ...`` as the README and the CLI print it."""
        ins = ", ".join(f"{a.name}[{a.size}]" for a in self.inputs)
        outs = ", ".join(f"{a.name}[{a.size}]" for a in self.outputs)
        return f"{self.name}({ins}) -> {outs}"

    def input(self, name: str) -> ArgSpec:
        return _named(self.inputs, name, f"{self.name} input")

    def output(self, name: str) -> ArgSpec:
        return _named(self.outputs, name, f"{self.name} output")


def _named(args, name, what):
    for a in args:
        if a.name == name:
            return a
    raise ContractError(f"no {what} {name!r}")


@dataclass(frozen=True)
class Contract:
    """contract.json: the robot, its rates (Hz) and its functions by name."""

    path: Path
    robot: str
    rates_hz: dict
    functions: dict

    def __getitem__(self, name: str) -> FunctionSpec:
        try:
            return self.functions[name]
        except KeyError:
            raise ContractError(f"{self.path}: no function {name!r}; re-run `make derive`") from None

    def rate_hz(self, name: str) -> float | None:
        """The rate a function runs at, in Hz (None for the plant's continuous functions)."""
        return self.rates_hz.get(self[name].rate)


def signatures(contract: Contract) -> str:
    """The function list, one signature per line with its rate (README, CLI help)."""
    rows = []
    for f in contract.functions.values():
        hz = contract.rates_hz.get(f.rate)
        rate = f"{f.rate} ({hz:g} Hz)" if hz else f.rate
        kind = "C + twin" if f.fixed_point else "twin"
        rows.append(f"{f.signature():<76} {kind:<8} {rate}")
    return "\n".join(rows) + "\n"


def _read_json(path: Path, hint: str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ContractError(f"{path} not found: run `{hint}`")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ContractError(f"{path}: unreadable ({type(e).__name__}); re-run `{hint}`") from None
    if not isinstance(data, dict):
        raise ContractError(f"{path}: not a JSON object; re-run `{hint}`")
    return data


def _arg_specs(path, where, items) -> tuple[ArgSpec, ...]:
    out = []
    for a in items:
        size = a.get("shape", [None])[0] if isinstance(a, dict) else None
        if not (isinstance(size, int) and size > 0 and isinstance(a.get("name"), str)):
            raise ContractError(f"{path}: {where}: argument without a name and shape [n]")
        out.append(ArgSpec(a["name"], size, a.get("doc", "")))
    return tuple(out)


def load_contract(gen_dir: str | Path) -> Contract:
    """Read ``<gen_dir>/contract.json`` (gen_dir is ``generated/<robot>``)."""
    path = Path(gen_dir) / CONTRACT_FILE
    data = _read_json(path, "make derive")
    try:
        fns = {}
        for f in data["functions"]:
            fns[f["name"]] = FunctionSpec(
                f["name"], f.get("doc", ""), f["rate"], bool(f["fixed_point"]),
                _arg_specs(path, f["name"], f["inputs"]), _arg_specs(path, f["name"], f["outputs"]),
                tuple(tuple(float(v) for v in row) for row in f["matrix"]) if "matrix" in f else None)
        return Contract(path, data["robot"], dict(data["rates_hz"]), fns)
    except (KeyError, TypeError) as e:
        raise ContractError(f"{path}: malformed ({e!s}); re-run `make derive`") from None


# ----------------------------------------------------------------------------- manifest
@dataclass(frozen=True)
class Fmt:
    """One element of one fixed-point argument: real = n / 2^frac, n in [lo, hi]."""

    lo: int
    hi: int
    frac: int

    def to_int(self, v: float) -> int:
        """round(v 2^frac) half up, saturated to [lo, hi] (NaN -> lo), as the C converters."""
        if not v == v:
            return self.lo
        if math.isinf(v):
            return self.hi if v > 0 else self.lo
        return int(min(max(math.floor(math.ldexp(v, self.frac) + 0.5), self.lo), self.hi))

    def to_real(self, n: int) -> float:
        return math.ldexp(n, -self.frac)


@dataclass(frozen=True)
class ManifestArg:
    """One argument of a fixed-point function as the manifest gives it."""

    name: str
    ctype: str
    fmts: tuple[Fmt, ...]
    min: tuple[float, ...]
    max: tuple[float, ...]
    max_abs_error: tuple[float, ...] | None

    @property
    def size(self) -> int:
        return len(self.fmts)

    @property
    def frac(self) -> list[int]:
        return [f.frac for f in self.fmts]

    @property
    def int_min(self) -> list[int]:
        return [f.lo for f in self.fmts]

    @property
    def int_max(self) -> list[int]:
        return [f.hi for f in self.fmts]

    @property
    def width(self) -> int:
        """Bytes per element."""
        return CTYPES[self.ctype][0]


@dataclass(frozen=True)
class ManifestFunction:
    name: str
    c_symbol: str
    header: str
    inputs: tuple[ManifestArg, ...]
    outputs: tuple[ManifestArg, ...]
    raw: dict

    def input(self, name: str) -> ManifestArg:
        return _named(self.inputs, name, f"{self.name} input")

    def output(self, name: str) -> ManifestArg:
        return _named(self.outputs, name, f"{self.name} output")

    def arg(self, name: str) -> ManifestArg:
        for a in self.inputs + self.outputs:
            if a.name == name:
                return a
        raise ContractError(f"manifest: no argument {self.name}.{name}")


@dataclass(frozen=True)
class Manifest:
    """manifest.json: the fixed-point functions by name, in generation order."""

    path: Path
    robot: str
    functions: dict
    raw: dict

    def __getitem__(self, name: str) -> ManifestFunction:
        try:
            return self.functions[name]
        except KeyError:
            raise ContractError(f"{self.path}: no function {name!r}; re-run `make c`") from None

    def fmt(self, func: str, arg: str) -> list[Fmt]:
        return list(self[func].arg(arg).fmts)

    def check_against(self, contract: Contract) -> None:
        """Every fixed-point function of the contract is here with the contract's shapes."""
        for spec in contract.functions.values():
            if not spec.fixed_point:
                continue
            f = self[spec.name]
            for kind, want, got in (("inputs", spec.inputs, f.inputs), ("outputs", spec.outputs, f.outputs)):
                w = [(a.name, a.size) for a in want]
                g = [(a.name, a.size) for a in got]
                if w != g:
                    raise ContractError(f"{self.path}: {spec.name} {kind} are {g}, the contract "
                                        f"says {w}; re-run `make c`")


def _manifest_arg(path, where, d, is_out) -> ManifestArg:
    name = d.get("name")
    ctype = d.get("ctype")
    if ctype not in CTYPES:
        raise ContractError(f"{path}: {where}.{name}: ctype {ctype!r} not one of {sorted(CTYPES)}")
    keys = ["frac_bits", "min", "max", "int_min", "int_max"] + (["max_abs_error"] if is_out else [])
    for k in keys:
        if k not in d:
            raise ContractError(f"{path}: {where}.{name} has no {k!r}; re-run `make c`")
    n = len(d["frac_bits"])
    if n == 0 or any(len(d[k]) != n for k in keys):
        raise ContractError(f"{path}: {where}.{name}: element lists differ in length")
    _, cmin, cmax = CTYPES[ctype]
    fmts = []
    for i, (lo, hi, fb) in enumerate(zip(d["int_min"], d["int_max"], d["frac_bits"])):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (lo, hi, fb)):
            raise ContractError(f"{path}: {where}.{name}[{i}]: int_min/int_max/frac_bits must be integers")
        if not cmin <= lo <= hi <= cmax:
            raise ContractError(f"{path}: {where}.{name}[{i}]: [{lo}, {hi}] not inside {ctype}")
        fmts.append(Fmt(lo, hi, fb))
    return ManifestArg(name, ctype, tuple(fmts), tuple(d["min"]), tuple(d["max"]),
                       tuple(d["max_abs_error"]) if is_out else None)


def load_manifest(c_dir: str | Path) -> Manifest:
    """Read ``<c_dir>/manifest.json`` (c_dir is ``generated/<robot>/c``)."""
    path = Path(c_dir) / MANIFEST_FILE
    data = _read_json(path, "make c")
    try:
        fns = {}
        for f in data["functions"]:
            where = f["name"]
            fns[where] = ManifestFunction(
                where, f["c_symbol"], f["header"],
                tuple(_manifest_arg(path, where, a, False) for a in f["inputs"]),
                tuple(_manifest_arg(path, where, a, True) for a in f["outputs"]), f)
        return Manifest(path, data.get("robot", ""), fns, data)
    except (KeyError, TypeError) as e:
        raise ContractError(f"{path}: malformed ({e!s}); re-run `make c`") from None
