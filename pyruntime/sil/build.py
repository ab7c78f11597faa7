"""Build the SIL library: render the loop's header, emit the CasADi C of the float plant
and ball steps, and compile ``sil_loop.c`` + that C + ``generated/<robot>/c/wmr_control.c``
+ the host build of the firmware (the motion controller's and the axis controller's
application code with ``hal_host.c`` and ``fw_host_api.c``, configured by
``firmware/tools/gen_config.py`` for the robot and board files) with gcc into one shared
library.

The header ``sil_layout.h`` is rendered (``wmrio.render``) from the packed layouts of
``pyruntime/layout.py`` and the manifest's formats: the set-point, log and view structs,
and ``sil_params_t`` with one ``sil_fmt_t`` array per argument of every fixed-point
function. Nothing about the shapes is typed in the C or here.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from pyruntime.layout import MODES, Layouts
from pyruntime.plant import PlantError, ideal_step, motor_substep
from pyruntime.twins import GeneratedMissingError, Twins, project_root
from pyruntime.world import ball_step
from wmrio.contract import Manifest
from wmrio.render import environment

HERE = Path(__file__).resolve().parent
LOOP_C = HERE / "sil_loop.c"
FW_DIR = HERE.parents[1] / "firmware"
# the firmware's host build (firmware/Makefile HOST_SRCS and HOST_CFLAGS, less -Werror)
FW_SRCS = ["src/fw_app.c", "src/fw_proto.c", "src/fw_alink.c", "src/fw_axis.c", "src/hal_host.c",
           "src/fw_host_api.c", "host/wmr_fw_new.c"]
# (+ the per-thread pointers in the initial-exec model, the firmware's symbols hidden and
# link-time optimisation across it, the loop and the laws: the firmware runs at the current
# rate, 2.4 M ticks per 8 x 30 s batch; these take its cost from 3.2x to 1.8x the direct loop's)
FW_FLAGS = ["-std=c99", "-O2", "-fPIC", "-ftls-model=initial-exec", "-fvisibility=hidden", "-flto",
            "-DFW_HOST", "-DFW_PROTO_FULL=1", "-DFW_LAW_LYAPUNOV=1", "-DFW_LAW_COMPUTED_TORQUE=1"]
LTO = ["-flto"]
HEADER = "sil_layout.h"
FLAGS = ["-O2", "-fno-math-errno", "-fPIC", "-shared", "-std=c99", "-D_DEFAULT_SOURCE",
         "-Werror=incompatible-pointer-types", "-Werror=implicit-function-declaration"]


class SilError(ValueError):
    """SIL cannot be built or run (one-line message)."""


def build_dir_default(twins: Twins) -> Path:
    """$WMR_SIL_BUILD, else build/sil in the checkout (git-ignored, like build/firmware)."""
    env = os.environ.get("WMR_SIL_BUILD")
    return Path(env) if env else project_root(twins.robot) / "build" / "sil"


def c_dir_default(twins: Twins) -> Path:
    """generated/<robot>/c next to the twins' casadi/ folder."""
    return twins.gen_dir / "c"


# ----------------------------------------------------------------------------- parameters
def fmt_field(func: str, arg: str) -> str:
    """The sil_params_t field holding the formats of one argument."""
    return f"{func}_{arg}"


def param_fields(manifest: Manifest, lay: Layouts) -> list:
    """sil_params_t's fields, in order: (name, C type, count or None, comment).

    One sil_fmt_t array per argument of every fixed-point function (the manifest's), the
    robot file's gains, then the loop's scalars."""
    out = []
    for f in manifest.functions.values():
        for a in f.inputs + f.outputs:
            out.append((fmt_field(f.name, a.name), "sil_fmt_t", a.size, f"{f.name}.{a.name}"))
    for law in ("lyapunov", "computed_torque"):
        for key in ("Kp", "Kd"):
            out.append((f"gain_{law}_{key}", "double", manifest[law].input(key).size,
                        "gains (robot file)"))
    out += [
        ("dt", "double", None, "motion period, s"),
        ("counts_per_rad", "double", None, "encoder counts per wheel radian"),
        ("eta_per_count", "double", (lay.n_x - lay.n_q) * lay.n_wheels,
         "eta_i per count of wheel j in one motion period, [i * wheels + j]"),
        ("adc_counts_per_amp", "double", None, "current sensor + ADC: counts = zero + i x this"),
        ("v_bus", "double", None, "V"),
        ("adc_zero", "int32_t", None, "mid-scale count"),
        ("adc_max", "int32_t", None, "2^bits - 1"),
        ("n_sub", "int32_t", None, "current periods per motion period"),
        ("plant_motor", "int32_t", None, "0: sil_plant(xp, tau); 1: sil_plant(xp, V) per current period"),
        ("n_xp", "int32_t", None, "plant state size"),
        ("feedback_encoders", "int32_t", None, "0: true state; 1: encoder odometry"),
        ("firmware", "int32_t", None, "1: the host firmware runs the robot's side (motion + two axis "
         "controllers over the axis link)"),
    ]
    return out


def render_header(manifest: Manifest, lay: Layouts) -> str:
    """sil_layout.h for these layouts and this manifest."""
    env = environment(HERE)
    return env.get_template(f"{HEADER}.jinja").render(
        modes=MODES, packed=[lay.setpoint, lay.log, lay.view],
        params=param_fields(manifest, lay))


def check_header(manifest: Manifest, c_dir: Path) -> None:
    """The header's WMR_<F>_<A>_FRAC_i macros agree with the manifest (both generated)."""
    h = (c_dir / "wmr_control.h").read_text(encoding="utf-8")
    for f in manifest.functions.values():
        for a in f.inputs + f.outputs:
            for i, fm in enumerate(a.fmts):
                m = re.search(rf"#define WMR_{f.name.upper()}_{a.name.upper()}_FRAC_{i} (\d+)\n", h)
                if not m or int(m.group(1)) != fm.frac:
                    raise GeneratedMissingError(f"{c_dir}: wmr_control.h and manifest.json disagree on "
                                   f"{f.name}.{a.name}[{i}]; re-run `make c`")


# ----------------------------------------------------------------------------- CasADi C
def casadi_functions(twins: Twins, plant: str, world) -> list:
    """The float parts of the loop as CasADi functions: plant step and ball step."""
    lay = twins.layouts
    n = lay.plant_size(plant)
    if plant == "ideal":
        F = ideal_step(twins)
        xp = ca.SX.sym("xp", n)
        u = ca.SX.sym("tau", twins.contract["dynamics"].input("tau").size)
        fp = ca.Function("sil_plant", [xp, u], [F(xp, u)], ["xp", "tau"], ["xp_next"])
    elif plant == "motor":
        F, _ = motor_substep(twins)
        xp = ca.SX.sym("xp", n)
        u = ca.SX.sym("V", lay.n_i)
        fp = ca.Function("sil_plant", [xp, u], [F(x0=xp, p=u)["xf"]], ["xp", "V"], ["xp_next"])
    else:
        raise PlantError(f"unknown plant {plant!r}")
    ball = ca.SX.sym("ball", lay.view.n("ball"))
    g = ca.SX.sym("in_goal", 1)
    xb = ca.SX.sym("xp", n)
    if world is not None:
        dt = 1.0 / twins.robot.rates["motion_hz"]
        bn, gn = ball_step(ball, xb[0:lay.n_x], dt, world.size, world.goal, world.body, world.ball, g)
    else:
        bn, gn = ball, g
    fb = ca.Function("sil_ball", [ball, xb, g], [bn, gn], ["ball", "xp", "in_goal"],
                     ["ball_next", "in_goal_next"])
    return [fp, fb]


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise SilError("SIL needs gcc (or cc) on PATH to build the fixed-point C")
    return cc


def firmware_config(twins: Twins, board_path: Path, c_dir: Path, out: Path) -> list:
    """fw_config.h and fw_formats.h of the firmware for this robot and board (gen_config.py,
    as firmware/Makefile runs it); returns the files written."""
    r = subprocess.run([sys.executable, str(FW_DIR / "tools" / "gen_config.py"), "--robot", str(twins.robot.path),
                        "--board", str(board_path), "--manifest", str(c_dir / "manifest.json"),
                        "--out", str(out)], capture_output=True, text=True)
    if r.returncode != 0:
        msg = (r.stderr or r.stdout).strip().splitlines()
        raise SilError(f"firmware configuration failed: {msg[-1] if msg else r.returncode}")
    return sorted(p for p in out.iterdir() if p.suffix == ".h")


def build_library(twins: Twins, manifest: Manifest, plant: str, world=None,
                  c_dir: Path | None = None, build_dir: Path | None = None,
                  board_path: Path | None = None) -> Path:
    """Render the header, emit the CasADi C, then gcc it all into one .so.

    Content-addressed (hash of every source and flag): an existing library is reused, a
    new one is built in a private temporary folder and renamed into place atomically.
    """
    c_dir = Path(c_dir) if c_dir else c_dir_default(twins)
    build_dir = Path(build_dir) if build_dir else build_dir_default(twins)
    cc = _cc()
    tmp = Path(tempfile.mkdtemp(prefix="sil-"))
    try:
        cg = ca.CodeGenerator("sil_casadi.c", {"with_header": True})
        for f in casadi_functions(twins, plant, world):
            cg.add(f)
        cg.generate(str(tmp) + os.sep)
        (tmp / HEADER).write_text(render_header(manifest, twins.layouts), encoding="utf-8")
        fw_gen = tmp / "fwgen"
        fw_cfg = firmware_config(twins, Path(board_path) if board_path else FW_DIR / "board.toml", c_dir, fw_gen)
        fw_src = FW_DIR / "src"
        fw_c = [FW_DIR / f for f in FW_SRCS]
        h = hashlib.sha256()
        srcs = [LOOP_C, tmp / HEADER, tmp / "sil_casadi.c", tmp / "sil_casadi.h",
                c_dir / "wmr_control.c", c_dir / "wmr_control.h", c_dir / "wmr_fixed.h",
                *fw_cfg, *sorted(fw_src.glob("*.[ch]")), FW_DIR / "host" / "wmr_fw_new.c"]
        for p in srcs:
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
        h.update(" ".join(FLAGS + FW_FLAGS + LTO).encode())
        so = build_dir / f"libsil_{h.hexdigest()[:16]}.so"
        if so.is_file():
            return so
        try:
            build_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SilError(f"{build_dir}: cannot create the SIL build folder ({e.strerror})") from None
        out = tmp / so.name
        inc = ["-I", str(fw_src), "-I", str(fw_gen), "-I", str(c_dir)]
        objs = []
        for f in fw_c:   # the firmware's own flags (FW_HOST: instances, per-thread pointers)
            o = tmp / f"fw_{f.stem}.o"
            subprocess.run([cc, *FW_FLAGS, *inc, "-c", str(f), "-o", str(o)],
                           check=True, cwd=tmp, capture_output=True, text=True)
            objs.append(str(o))
        subprocess.run([cc, *FLAGS, *LTO, "-I", str(tmp), *inc, "-o", str(out), str(LOOP_C),
                        str(tmp / "sil_casadi.c"), str(c_dir / "wmr_control.c"), *objs, "-lm"],
                       check=True, cwd=tmp, capture_output=True, text=True)
        fd, part = tempfile.mkstemp(prefix=f".{so.name}.", dir=build_dir)
        os.close(fd)
        shutil.copyfile(out, part)
        os.replace(part, so)
        return so
    except subprocess.CalledProcessError as e:
        first = [ln for ln in (e.stderr or "").strip().splitlines() if "error" in ln] or \
            (e.stderr or "").strip().splitlines()
        raise SilError(f"gcc failed building the SIL library: {first[0] if first else e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
