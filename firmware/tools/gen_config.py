"""Render the firmware's build-time headers from the robot file, the board file and the
generated code's manifest.

    python gen_config.py --robot robots/paper.toml --board firmware/board.toml \
        --manifest generated/paper/c/manifest.json --out build/firmware/gen

writes fw_config.h (rates, clocks, sensor scales as integer multiply/shift pairs),
fw_formats.h (the C type of every argument of every generated function, from the
manifest) and board.json (the same sensor scales, for the SIL simulator).
Every conversion constant is computed here, in Python, so the firmware has no float.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

import jinja2

WIRE_FRAC = 16  # link and internal setpoints/gains: real = int / 2^16 (Q16.16 in int32)

# The generated functions the firmware calls, with the shapes its call sites assume
# (inputs, then outputs). This is the firmware's side of the contract in issue 4.
CONTRACT = {
    "lyapunov": ([("x", 5), ("q_d", 3), ("Kp", 3), ("Kd", 3)], [("tau", 2)]),
    "computed_torque": ([("x", 5), ("p_d", 2), ("p_d_dot", 2), ("p_d_ddot", 2),
                         ("Kp", 2), ("Kd", 2)], [("tau", 2)]),
    "odometry": ([("q", 3), ("dtheta", 2)], [("q_next", 3)]),
    "torque_to_current": ([("tau", 2)], [("i_ref", 2)]),
    "current_loop": ([("i_ref", 2), ("i_meas", 2), ("integ", 2)],
                     [("duty", 2), ("integ_next", 2)]),
}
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


def check_manifest(manifest: dict) -> dict:
    """Index the manifest by function name; check it against CONTRACT."""
    funcs = {f["name"]: f for f in manifest.get("functions", [])}
    for name, (ins, outs) in CONTRACT.items():
        if name not in funcs:
            raise ConfigError(f"manifest: function {name!r} missing (the firmware calls it)")
        f = funcs[name]
        for kind, want in (("inputs", ins), ("outputs", outs)):
            got = [(a["name"], len(a["frac_bits"])) for a in f[kind]]
            if got != want:
                raise ConfigError(f"manifest: {name} {kind} are {got}, the firmware expects {want}")
            for a in f[kind]:
                if a["ctype"] not in CTYPES:
                    raise ConfigError(f"manifest: {name}.{a['name']}: ctype {a['ctype']!r} "
                                      f"not one of {sorted(CTYPES)}")
    return funcs


def build(robot: dict, board: dict, manifest: dict, robot_name: str) -> dict:
    """All values the templates print, computed and checked here."""
    funcs = check_manifest(manifest)
    rates, motor, geo = robot["rates"], robot["motor"], robot["robot"]
    current_hz, motion_hz = rates["current_hz"], rates["motion_hz"]
    motion_div = exact_int(current_hz / motion_hz, "[rates] current_hz / motion_hz")
    if not 1 <= motion_div <= 255:
        raise ConfigError(f"current_hz / motion_hz = {motion_div} must be in 1..255")
    fosc = exact_int(board["clock"]["fosc_hz"], "[clock] fosc_hz")
    post = exact_int(board["pwm"]["postscale"], "[pwm] postscale")
    if not 1 <= post <= 16:
        raise ConfigError("[pwm] postscale must be in 1..16 (PTCON0 PTOPS)")
    ptper = exact_int(fosc / (4 * current_hz * post), "fosc / (4 current_hz postscale)") - 1
    if not 1 <= ptper <= 0x0FFF:
        raise ConfigError(f"PTPER = {ptper} does not fit the 12-bit PWM period register")
    baud = board["link"]["baud"]
    spbrg = round(fosc / (4 * baud)) - 1
    baud_err = abs(fosc / (4 * (spbrg + 1)) / baud - 1)
    if not (0 <= spbrg <= 0xFFFF and baud_err < 0.02):
        raise ConfigError(f"baud {baud} not reachable from {fosc} Hz (error {baud_err:.1%})")
    telem_div = exact_int(motion_hz / board["link"]["telemetry_hz"],
                          "motion_hz / [link] telemetry_hz")
    timeout_ticks = exact_int(board["link"]["timeout_s"] * current_hz,
                              "[link] timeout_s * current_hz")
    if not 1 <= timeout_ticks <= 65535:
        raise ConfigError("link timeout must be 1..65535 current-loop ticks")
    enc = board["encoder"]
    cpw = exact_int(enc["lines"] * enc["quadrature"] * motor["N"],
                    "encoder counts per wheel turn (lines x quadrature x N)")
    window = exact_int(enc["velocity_window"], "[encoder] velocity_window")
    if window not in (1, 2, 4, 8, 16):
        raise ConfigError("[encoder] velocity_window must be a power of two up to 16")
    rad_per_count = 2 * math.pi / cpw
    T = 1.0 / motion_hz
    r, l = geo["r"], geo["l"]

    odo = funcs["odometry"]
    dtheta_frac = odo["inputs"][1]["frac_bits"]
    k_dtheta = [scale(rad_per_count * 2**f, f"dtheta[{i}] scale") for i, f in enumerate(dtheta_frac)]
    k_eta1 = scale(r / 2 * rad_per_count / (window * T) * 2**WIRE_FRAC, "eta1 scale")
    k_eta2 = scale(r / (2 * l) * rad_per_count / (window * T) * 2**WIRE_FRAC, "eta2 scale")
    imeas_frac = funcs["current_loop"]["inputs"][1]["frac_bits"]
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
        a = next(a for a in funcs[fname]["inputs"] if a["name"] == arg)
        lo = [math.ceil(v * 2**WIRE_FRAC) for v in a["min"]]
        hi = [math.floor(v * 2**WIRE_FRAC) for v in a["max"]]
        law = "lyapunov" if fname == "lyapunov" else "computed_torque"
        for i, v in enumerate(q16(g[law][arg])):
            if not lo[i] <= v <= hi[i]:
                raise ConfigError(f"[gains.{law}] {arg}[{i}] = {g[law][arg][i]} outside the "
                                  f"generated code's range [{a['min'][i]}, {a['max'][i]}]")
        gain_range[key] = (lo, hi)
        # the default gains in the generated code's own format (fw_init stores these)
        gain_init[key] = [to_format(v, WIRE_FRAC, f, a["ctype"])
                          for v, f in zip(q16(g[law][arg]), a["frac_bits"])]
    args = []
    for name, f in funcs.items():
        if name not in CONTRACT:
            continue
        for kind in ("inputs", "outputs"):
            for a in f[kind]:
                lo, hi = CTYPES[a["ctype"]]
                args.append({"func": name, "arg": a["name"], "FUNC": name.upper(),
                             "ARG": a["name"].upper(), "ctype": a["ctype"],
                             "lo": lo, "hi": hi, "len": len(a["frac_bits"]),
                             "bits": 32 if a["ctype"] == "int32_t" else 16,
                             "frac": a["frac_bits"]})
    headers = sorted({funcs[n].get("header", "wmr_control.h") for n in CONTRACT})
    return {
        "robot": robot_name, "wire_frac": WIRE_FRAC,
        "current_hz": exact_int(current_hz, "current_hz"), "motion_hz": exact_int(motion_hz, "motion_hz"),
        "motion_div": motion_div, "telem_div": telem_div, "timeout_ticks": timeout_ticks,
        "fosc": fosc, "pwm_post": post, "ptper": ptper, "duty_full": 4 * (ptper + 1),
        "spbrg": spbrg, "baud": baud, "baud_err_ppm": round(baud_err * 1e6),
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
        "link_timeout_ticks": v["timeout_ticks"], "telemetry_div": v["telem_div"],
        "wire_frac_bits": v["wire_frac"], "baud": v["baud"],
        "gain_range_q16": v["gain_range"],
    }


def render(values: dict, out: Path) -> None:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(Path(__file__).parent / "templates"),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
        keep_trailing_newline=True)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("fw_config.h", "fw_formats.h"):
        text = env.get_template(name + ".jinja").render(**values)
        _write_if_changed(out / name, text)
    _write_if_changed(out / "board.json", json.dumps(board_json(values), indent=2) + "\n")


def _write_if_changed(path: Path, text: str) -> None:
    # keeps make from rebuilding everything when nothing changed
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--board", required=True)
    ap.add_argument("--manifest", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        robot = tomllib.loads(Path(a.robot).read_text())
        board = tomllib.loads(Path(a.board).read_text())
        manifest = json.loads(Path(a.manifest).read_text())
        render(build(robot, board, manifest, Path(a.robot).stem), Path(a.out))
    except (OSError, ConfigError, KeyError, json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        print(f"gen_config: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
