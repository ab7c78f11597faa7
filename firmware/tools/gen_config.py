"""Render the firmware's build-time headers from the robot file, the board file and the
generated code's manifest.

    python gen_config.py --robot robots/paper.toml --board firmware/board.toml \
        --manifest generated/paper/c/manifest.json --out build/firmware/gen

writes fw_config.h (rates, clocks, sensor scales as integer multiply/shift pairs),
fw_formats.h (the C type of every argument of every generated function, from the
manifest) and board.json (the same sensor scales, for the SIL simulator).
Every conversion constant is computed here, in Python, so the firmware has no float.

Shapes, rates and integer ranges come from the contract (wmrio.contract: contract.json
next to the manifest's folder, and manifest.json), never from a table typed here.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # run as a script by firmware/Makefile
    sys.path.insert(0, str(ROOT))
from wmrio.board import BoardError, load_board_doc  # noqa: E402
from wmrio.contract import Contract, ContractError, Manifest, load_contract, load_manifest  # noqa: E402
from wmrio.render import environment, write_text  # noqa: E402

WIRE_FRAC = 16  # link and internal setpoints/gains: real = int / 2^16 (Q16.16 in int32)

# The generated functions the firmware calls and the rate each one runs at in it. Their
# shapes are the contract's (contract.json); the C call sites assert the lengths they
# index (WMR_<F>_<A>_LEN of the generated header) and check_contract() the relations
# between them (x = pose ++ eta, one element per wheel, ...).
FW_CALLS = {"lyapunov": "motion", "computed_torque": "motion", "odometry": "motion",
            "torque_to_current": "motion", "current_loop": "current", "current_loop_1": "current"}
CTYPES = {"int16_t": ("INT16_MIN", "INT16_MAX"), "int32_t": ("INT32_MIN", "INT32_MAX")}


class ConfigError(ValueError):
    """Inputs the firmware cannot be built from; the message says which and why."""


def scale(c: float, what: str) -> tuple[int, int]:
    """(mul, shr) with round(v * c) ~= (v * mul) >> shr, 1 <= shr <= 30 and
    mul <= 32767, so that an int16 v times mul fits an int32 (16x16->32 on the PIC)."""
    if not (c > 0 and math.isfinite(c)):
        raise ConfigError(f"{what}: scale factor must be > 0, got {c!r}")
    shr = 30
    while shr >= 1 and round(c * 2**shr) > 32767:
        shr -= 1
    if shr < 1:
        raise ConfigError(f"{what}: scale factor {c:g} too large for a 16-bit multiplier")
    mul = round(c * 2**shr)
    if mul < 256:
        raise ConfigError(f"{what}: scale factor {c:g} too small (multiplier {mul} < 256)")
    return mul, shr


def to_format(v: int, frac_from: int, frac_to: int, ctype: str) -> int:
    """v with frac_from fractional bits -> frac_to, as the firmware's conversion jobs do it
    (fw_cvs = FW_ARG(FW_REQ(...))): a left shift saturates to int32, a right shift rounds
    half up, then the value saturates to ctype."""
    s = frac_to - frac_from
    if s > 0:
        v = min(max(v << s, -2**31), 2**31 - 1)
    elif s < 0:
        w = v >> (-s - 1)
        v = (w >> 1) + (w & 1)
    lo, hi = {"int16_t": (-2**15, 2**15 - 1), "int32_t": (-2**31, 2**31 - 1)}[ctype]
    return min(max(v, lo), hi)


def exact_int(v: float, what: str) -> int:
    n = round(v)
    if abs(v - n) > 1e-9 * max(1.0, abs(v)):
        raise ConfigError(f"{what} must be an integer, got {v:g}")
    return n


def check_contract(contract: Contract, manifest: Manifest) -> dict:
    """The functions the firmware calls, from the manifest, checked against the contract:
    present, fixed point, run at the firmware's rate for them, shaped as contract.json says,
    and related as the call sites use them (eq. 12: one element per wheel; the laws' state
    x is the odometry's pose followed by eta). Returns {name: ManifestFunction}."""
    try:
        manifest.check_against(contract)
        funcs = {name: manifest[name] for name in FW_CALLS}
        for name, rate in FW_CALLS.items():
            spec = contract[name]
            if not spec.fixed_point:
                raise ConfigError(f"contract: {name} has no fixed-point C (the firmware calls it)")
            if spec.rate != rate:
                raise ConfigError(f"contract: {name} runs at {spec.rate!r}, the firmware runs it "
                                  f"in its {rate!r} loop")
        wheels = contract["eta_from_wheels"].input("omega").size
        n_eta = contract["eta_from_wheels"].output("eta").size
        n_q = contract["odometry"].input("q").size
        per_wheel = [("odometry", "dtheta"), ("torque_to_current", "tau"),
                     ("torque_to_current", "i_ref"), ("current_loop", "i_ref"),
                     ("current_loop", "i_meas"), ("current_loop", "integ"),
                     ("current_loop", "duty"), ("lyapunov", "tau"), ("computed_torque", "tau")]
        for f, a in per_wheel:
            if funcs[f].arg(a).size != wheels:
                raise ConfigError(f"contract: {f}.{a} has {funcs[f].arg(a).size} elements, "
                                  f"the robot has {wheels} wheels")
        # the axis controller runs current_loop_1 on its wheel's element of current_loop's
        # arguments (the link carries them in current_loop's formats)
        for a in funcs["current_loop_1"].inputs + funcs["current_loop_1"].outputs:
            whole = funcs["current_loop"].arg(a.name)
            if a.size != 1 or a.ctype != whole.ctype or any(f != a.frac[0] for f in whole.frac):
                raise ConfigError(f"contract: current_loop_1.{a.name} is not one wheel's element "
                                  f"of current_loop.{a.name} (size 1, the same C type and format)")
        for law in ("lyapunov", "computed_torque"):
            if funcs[law].input("x").size != n_q + n_eta:
                raise ConfigError(f"contract: {law}.x is not the pose ({n_q}) and eta ({n_eta})")
        if funcs["odometry"].output("q_next").size != n_q:
            raise ConfigError("contract: odometry q_next and q differ in size")
    except ContractError as e:
        raise ConfigError(str(e)) from None
    return funcs


def eta_gains(contract: Contract) -> tuple[float, float]:
    """(a, b) of eta = [[a, a], [b, -b]] omega (eq. 12 inverted, contract.json's matrix):
    the sum/difference form the firmware's speed code computes; ConfigError otherwise."""
    m = contract["eta_from_wheels"].matrix
    if m is None or len(m) != 2 or any(len(row) != 2 for row in m):
        raise ConfigError("contract: eta_from_wheels has no 2x2 matrix")
    (a0, a1), (b0, b1) = m
    tol = 1e-12 * max(abs(a0), abs(b0), 1e-300)
    if not (a0 > 0 and b0 > 0 and abs(a0 - a1) <= tol and abs(b0 + b1) <= tol):
        raise ConfigError(f"contract: eta_from_wheels = {[list(r) for r in m]} is not "
                          "[[a, a], [b, -b]] with a, b > 0 (the firmware computes eta1 from "
                          "the wheel sum and eta2 from the difference)")
    return a0, b0


def q16_range(fmt) -> tuple[int, int]:
    """The Q16 values v whose real value v / 2^16 lies in the manifest's exact range
    [int_min, int_max] / 2^frac (integer arithmetic): the gains the link accepts."""
    s = WIRE_FRAC - fmt.frac
    if s >= 0:
        return fmt.lo << s, fmt.hi << s
    return -((-fmt.lo) >> -s), fmt.hi >> -s   # ceil, floor


def build(robot: dict, board: dict, contract: Contract, manifest: Manifest, robot_name: str) -> dict:
    """All values the templates print, computed and checked here."""
    funcs = check_contract(contract, manifest)
    motor, geo = robot["motor"], robot["robot"]
    current_hz, motion_hz = contract.rate_hz("current_loop"), contract.rate_hz("odometry")
    for key, hz in (("current_hz", current_hz), ("motion_hz", motion_hz)):
        if robot.get("rates", {}).get(key, hz) != hz:
            raise ConfigError(f"[rates] {key} = {robot['rates'][key]:g} but {contract.path} says "
                              f"{hz:g}: re-run `make derive`")
    motion_div = exact_int(current_hz / motion_hz, "[rates] current_hz / motion_hz")
    if not 1 <= motion_div <= 255:
        raise ConfigError(f"current_hz / motion_hz = {motion_div} must be in 1..255")
    mb, ab = board["motion_board"], board["axis_board"]
    fosc = exact_int(mb["fosc_hz"], "[motion_board] fosc_hz")
    ax_fosc = exact_int(ab["fosc_hz"], "[axis_board] fosc_hz")
    post = exact_int(ab["pwm_postscale"], "[axis_board] pwm_postscale")
    if not 1 <= post <= 16:
        raise ConfigError("[axis_board] pwm_postscale must be in 1..16 (PTCON0 PTOPS)")
    ptper = exact_int(ax_fosc / (4 * current_hz * post), "fosc / (4 current_hz postscale)") - 1
    if not 1 <= ptper <= 0x0FFF:
        raise ConfigError(f"PTPER = {ptper} does not fit the 12-bit PWM period register")
    tmr_period = exact_int(fosc / (4 * motion_hz), "[motion_board] fosc / (4 motion_hz)")
    if not 1 <= tmr_period <= 65536:
        raise ConfigError(f"motion tick of {tmr_period} cycles does not fit the 16-bit timer")
    ax_tick = exact_int(ax_fosc / (4 * current_hz), "[axis_board] fosc / (4 current_hz)")

    def brg(f, baud, what):
        n = round(f / (4 * baud)) - 1
        err = abs(f / (4 * (n + 1)) / baud - 1)
        if not (0 <= n <= 0xFFFF and err < 0.02):
            raise ConfigError(f"{what}: baud {baud} not reachable from {f} Hz (error {err:.1%})")
        return n, err
    baud = board["link"]["baud"]
    spbrg, baud_err = brg(fosc, baud, "[link]")
    al_baud = board["axis_link"]["baud"]
    al_brg_m, _ = brg(fosc, al_baud, "[axis_link] on the motion board")
    al_brg_a, _ = brg(ax_fosc, al_baud, "[axis_link] on the axis board")
    al_bytes = 2 * (10 + 18)    # both requests and replies, fw_alink.h
    if al_bytes * 10 / al_baud > 0.8 / motion_hz:
        raise ConfigError(f"[axis_link] {al_baud} baud: {al_bytes} bytes per motion period take "
                          f"more than 80 % of it")
    telem_div = exact_int(motion_hz / board["link"]["telemetry_hz"],
                          "motion_hz / [link] telemetry_hz")
    timeout_ticks = exact_int(board["link"]["timeout_s"] * motion_hz,
                              "[link] timeout_s * motion_hz")
    if not 1 <= timeout_ticks <= 65535:
        raise ConfigError("link timeout must be 1..65535 motion periods")
    enc = board["encoder"]
    cpw = exact_int(enc["lines"] * enc["quadrature"] * motor["N"],
                    "encoder counts per wheel turn (lines x quadrature x N)")
    window = exact_int(enc["velocity_window"], "[encoder] velocity_window")
    if window not in (1, 2, 4, 8, 16):
        raise ConfigError("[encoder] velocity_window must be a power of two up to 16")
    rad_per_count = 2 * math.pi / cpw
    T = 1.0 / motion_hz
    a_eta, b_eta = eta_gains(contract)
    # SET_MODE 3: the front point by the mirror symmetry, valid for d = 0 only
    front = int(geo.get("d", 0.0) == 0.0)
    x_phi = funcs["computed_torque"].input("x").fmts[2]
    ct_x_pi = round(math.pi * 2**x_phi.frac)
    if max(abs(x_phi.lo), abs(x_phi.hi)) + ct_x_pi > 2**31 - 1:
        raise ConfigError("computed_torque x[2] + pi does not fit int32 (front point)")

    dtheta_frac = funcs["odometry"].input("dtheta").frac
    k_dtheta = [scale(rad_per_count * 2**f, f"dtheta[{i}] scale") for i, f in enumerate(dtheta_frac)]
    k_eta1 = scale(a_eta * rad_per_count / (window * T) * 2**WIRE_FRAC, "eta1 scale")
    k_eta2 = scale(b_eta * rad_per_count / (window * T) * 2**WIRE_FRAC, "eta2 scale")
    imeas_frac = funcs["current_loop"].input("i_meas").frac
    cpa = board["adc"]["counts_per_amp"]
    k_adc = [scale(2**f / cpa, f"i_meas[{i}] scale") for i, f in enumerate(imeas_frac)]
    k_wire_amp = scale(2**WIRE_FRAC / cpa, "ADC to Q16 amps")

    def q16(v):
        return [round(e * 2**WIRE_FRAC) for e in v]

    g = robot["gains"]
    # gains the PC may send: the generated code's input ranges, in Q16 (floor/ceil inwards)
    gain_range, gain_init = {}, {}
    for key, fname, arg in (("lyap_kp", "lyapunov", "Kp"), ("lyap_kd", "lyapunov", "Kd"),
                            ("ct_kp", "computed_torque", "Kp"), ("ct_kd", "computed_torque", "Kd")):
        a = funcs[fname].input(arg)
        lo, hi = (list(t) for t in zip(*(q16_range(f) for f in a.fmts)))
        law = fname
        for i, v in enumerate(q16(g[law][arg])):
            if not lo[i] <= v <= hi[i]:
                raise ConfigError(f"[gains.{law}] {arg}[{i}] = {g[law][arg][i]} outside the "
                                  f"generated code's range [{a.min[i]}, {a.max[i]}]")
        gain_range[key] = (lo, hi)
        # the default gains in the generated code's own format (fw_init stores these)
        gain_init[key] = [to_format(v, WIRE_FRAC, f, a.ctype)
                          for v, f in zip(q16(g[law][arg]), a.frac)]
    args = []
    for name, f in funcs.items():
        for a in f.inputs + f.outputs:
            lo, hi = CTYPES[a.ctype]
            args.append({"func": name, "arg": a.name, "FUNC": name.upper(),
                         "ARG": a.name.upper(), "ctype": a.ctype,
                         "lo": lo, "hi": hi, "len": a.size,
                         "bits": 32 if a.ctype == "int32_t" else 16, "frac": a.frac})
    headers = sorted({f.header for f in funcs.values()})
    return {
        "robot": robot_name, "wire_frac": WIRE_FRAC,
        "current_hz": exact_int(current_hz, "current_hz"), "motion_hz": exact_int(motion_hz, "motion_hz"),
        "motion_div": motion_div, "telem_div": telem_div, "timeout_ticks": timeout_ticks,
        "fosc": fosc, "ax_fosc": ax_fosc, "pwm_post": post, "ptper": ptper,
        "duty_full": 4 * (ptper + 1), "tmr_period": tmr_period, "ax_tick": ax_tick,
        "spbrg": spbrg, "baud": baud, "baud_err_ppm": round(baud_err * 1e6),
        "al_baud": al_baud, "al_brg_m": al_brg_m, "al_brg_a": al_brg_a,
        "front": front, "ct_x_pi": ct_x_pi,
        "motion_part": mb["part"], "axis_part": ab["part"],
        "cpw": cpw, "window": window, "window_log2": window.bit_length() - 1,
        "adc_zero": exact_int(board["adc"]["zero"], "[adc] zero"), "adc_cpa": cpa,
        "k_dtheta": k_dtheta, "k_eta1": k_eta1, "k_eta2": k_eta2, "k_adc": k_adc,
        "k_wire_amp": k_wire_amp,
        "lyap_kp": q16(g["lyapunov"]["Kp"]), "lyap_kd": q16(g["lyapunov"]["Kd"]),
        "ct_kp": q16(g["computed_torque"]["Kp"]), "ct_kd": q16(g["computed_torque"]["Kd"]),
        "args": args, "headers": headers, "gain_range": gain_range,
        "gain_init": gain_init,
        # per law: min (Kp then Kd), then max - min (one unsigned compare per gain)
        # the link's gain check, in message order (Lyapunov Kp, Kd, then computed torque Kp,
        # Kd): min and max - min per gain (one modular compare: v - min <= max - min)
        "gain_mins": [v for law in ("lyap", "ct") for v in
                      gain_range[law + "_kp"][0] + gain_range[law + "_kd"][0]],
        "gain_spans": [h - l for law in ("lyap", "ct") for l, h in
                       zip(gain_range[law + "_kp"][0] + gain_range[law + "_kd"][0],
                           gain_range[law + "_kp"][1] + gain_range[law + "_kd"][1])],
        "gain_min_zero": int(all(v == 0 for lo, _ in gain_range.values() for v in lo)),
    }


def board_json(v: dict) -> dict:
    """What a simulator needs to quantise sensors as the board does (see README)."""
    return {
        "robot": v["robot"], "current_hz": v["current_hz"], "motion_hz": v["motion_hz"],
        "motion_div": v["motion_div"], "encoder_counts_per_wheel_rev": v["cpw"],
        "encoder_counter_bits": 16, "velocity_window": v["window"],
        "adc_bits": 10, "adc_zero_counts": v["adc_zero"], "adc_counts_per_amp": v["adc_cpa"],
        "pwm_duty_full_counts": v["duty_full"], "duty_frac_bits": 15,
        "link_timeout_motion_periods": v["timeout_ticks"], "telemetry_div": v["telem_div"],
        "axis_timeout_ticks": 2 * v["motion_div"], "front_point": bool(v["front"]),
        "motion_part": v["motion_part"], "axis_part": v["axis_part"],
        "wire_frac_bits": v["wire_frac"], "baud": v["baud"],
        "gain_range_q16": v["gain_range"],
    }


def render(values: dict, out: Path) -> None:
    """fw_config.h, fw_formats.h and board.json into out (written only when they change,
    so make rebuilds nothing when nothing changed)."""
    env = environment(Path(__file__).parent / "templates")
    files = {name: env.get_template(name + ".jinja").render(**values)
             for name in ("fw_config.h", "fw_formats.h")}
    files["board.json"] = json.dumps(board_json(values), indent=2) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        write_text(out / name, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--board", required=True)
    ap.add_argument("--manifest", required=True, help="generated/<robot>/c/manifest.json")
    ap.add_argument("--contract", help="default: contract.json in the manifest's parent folder")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        robot = tomllib.loads(Path(a.robot).read_text())
        board = load_board_doc(a.board)     # the one strict board reader
        c_dir = Path(a.manifest).parent
        contract = load_contract(Path(a.contract).parent if a.contract else c_dir.parent)
        manifest = load_manifest(c_dir)
        render(build(robot, board, contract, manifest, Path(a.robot).stem), Path(a.out))
    except (OSError, ConfigError, ContractError, BoardError, KeyError, tomllib.TOMLDecodeError) as e:
        print(f"gen_config: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
