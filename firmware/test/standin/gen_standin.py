"""STAND-IN ONLY: writes a manifest.json and header shaped like the contract of issue 4,
so the firmware builds and its tests run before generated/<robot>/c/ lands.
The formats are deliberately mixed (int16/int32, different frac bits per function) so
that every conversion path of the firmware is exercised. Not product code."""
import json
from pathlib import Path

F = {  # name: (inputs, outputs); each arg (name, ctype, frac_bits, min, max)
    "lyapunov": ([("x", "int32_t", [20, 20, 16, 18, 16], [-12, -12, -6.3, -2, -10], [12, 12, 6.3, 2, 10]),
                  ("q_d", "int32_t", [20, 20, 16], [-12, -12, -6.3], [12, 12, 6.3]),
                  ("Kp", "int16_t", [12] * 3, [0] * 3, [7] * 3),
                  ("Kd", "int16_t", [12] * 3, [0] * 3, [7] * 3)],
                 [("tau", "int16_t", [12, 12], [-4, -4], [4, 4])]),
    "computed_torque": ([("x", "int32_t", [20, 20, 16, 18, 16], [-12, -12, -6.3, -2, -10], [12, 12, 6.3, 2, 10]),
                         ("p_d", "int32_t", [20, 20], [-12, -12], [12, 12]),
                         ("p_d_dot", "int16_t", [12, 12], [-2, -2], [2, 2]),
                         ("p_d_ddot", "int16_t", [12, 12], [-3, -3], [3, 3]),
                         ("Kp", "int16_t", [12] * 2, [0] * 2, [7] * 2),
                         ("Kd", "int16_t", [12] * 2, [0] * 2, [7] * 2)],
                        [("tau", "int16_t", [12, 12], [-4, -4], [4, 4])]),
    "odometry": ([("q", "int32_t", [24, 24, 26], [-12, -12, -6.3], [12, 12, 6.3]),
                  ("dtheta", "int16_t", [14, 14], [-1, -1], [1, 1])],
                 [("q_next", "int32_t", [24, 24, 26], [-12, -12, -6.3], [12, 12, 6.3])]),
    "torque_to_current": ([("tau", "int16_t", [12, 12], [-4, -4], [4, 4])],
                          [("i_ref", "int16_t", [11, 11], [-6, -6], [6, 6])]),
    "current_loop": ([("i_ref", "int16_t", [11, 11], [-6, -6], [6, 6]),
                      ("i_meas", "int16_t", [11, 11], [-10, -10], [10, 10]),
                      ("integ", "int32_t", [20, 20], [-1, -1], [1, 1])],
                     [("duty", "int16_t", [15, 15], [-1, -1], [1, 1]),
                      ("integ_next", "int32_t", [20, 20], [-1, -1], [1, 1])]),
}


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    funcs, h = [], ["/* STAND-IN for generated/<robot>/c/wmr_control.h (firmware tests only). */",
                    "#ifndef WMR_CONTROL_H", "#define WMR_CONTROL_H", "#include <stdint.h>"]
    for name, (ins, outs) in F.items():
        def arg(a, is_out):
            d = {"name": a[0], "ctype": a[1], "frac_bits": a[2], "min": a[3], "max": a[4]}
            if is_out:
                d["max_abs_error"] = [2 ** -f for f in a[2]]
            return d
        funcs.append({"name": name, "c_symbol": "wmr_" + name, "header": "wmr_control.h",
                      "inputs": [arg(a, False) for a in ins], "outputs": [arg(a, True) for a in outs]})
        params = []
        for a, is_out in [(a, False) for a in ins] + [(a, True) for a in outs]:
            U = f"WMR_{name.upper()}_{a[0].upper()}"
            h.append(f"#define {U}_LEN {len(a[2])}")
            h += [f"#define {U}_FRAC_{i} {f}" for i, f in enumerate(a[2])]
            params.append(f"{'' if is_out else 'const '}{a[1]} {a[0]}[{len(a[2])}]")
        h.append(f"void wmr_{name}({', '.join(params)});")
    h.append("#endif")
    (out / "wmr_control.h").write_text("\n".join(h) + "\n")
    (out / "manifest.json").write_text(json.dumps({"robot": "standin", "functions": funcs}, indent=1) + "\n")


if __name__ == "__main__":
    import sys
    main(Path(sys.argv[1]))
