"""PNG figures like the paper's: time histories (figs. 5, 7), 8 paths (figs. 8, 9), and
the ball experiment (figs. 15, 16); step and circle for the other wheel classes.  Rendered
to bytes so the CLI can write atomically."""

from __future__ import annotations

import io
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STAGE_COLOURS = {"approach": "#dde8f5", "turn": "#f7e3c6", "push": "#d9efd9", "done": "#eeeeee"}



def _circle_axes(ax) -> None:
    """The 10 m circle of the starts (figs. 8-9) on equal x, y axes [m]."""
    th = np.linspace(0, 2 * math.pi, 200)
    ax.plot(10 * np.cos(th), 10 * np.sin(th), ":", c="grey", lw=0.8)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")

def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


_LABEL = {"pil": "controller pil (the motion image on gpsim)"}


def _step(res) -> bytes:
    tr = res.traces[0]
    t, x = tr["t"], tr["x"]
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, k, lab in zip(axs, range(3), ("x [m]", "y [m]", "phi [rad]")):
        ax.plot(t, x[:, k], label=_LABEL.get(getattr(res, "controller", "c"), "controller c (fixed-point C)")
                if "x_float" in tr else None)
        if "x_float" in tr:
            ax.plot(t[:len(tr["x_float"])], tr["x_float"][:, k], "--", c="grey", lw=1,
                    label="controller float")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    sc = res.scenario
    tgt = list(sc.target)
    what = "q_d = " if sc.law == "lyapunov" else "caster point target p_d = "
    axs[0].set_title(f"{sc.name}: step response ({what}{tgt})")
    if sc.law == "ct":
        p = np.array([r["final_output_point"] for r in res.runs])
        axs[0].axhline(tgt[0], ls="--", c="k", lw=0.8)
        axs[1].axhline(tgt[1], ls="--", c="k", lw=0.8)
        axs[0].text(0.99, 0.05, f"output point -> {np.round(p[0], 3).tolist()}",
                    transform=axs[0].transAxes, ha="right")
    if "x_float" in tr:
        axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return _png(fig)


def _circle(res) -> bytes:
    fig, ax = plt.subplots(figsize=(7, 7))
    for j, (tr, run) in enumerate(zip(res.traces, res.runs)):
        x = tr["x"]
        ax.plot(x[:, 0], x[:, 1], lw=1.2, c=f"C{j % 10}")
        if "x_float" in tr:
            xf = tr["x_float"]
            ax.plot(xf[:, 0], xf[:, 1], "--", lw=0.8, c=f"C{j % 10}", alpha=0.7)
        ax.plot(x[0, 0], x[0, 1], "o", c="k", ms=4)
        ax.plot(x[-1, 0], x[-1, 1], "x", c="r", ms=6)
    ax.plot(0, 0, "k+", ms=14)
    _circle_axes(ax)
    law = "Lyapunov (fig. 8)" if res.scenario.law == "lyapunov" else "computed torque (fig. 9)"
    sil = f"; solid: controller {getattr(res, 'controller', 'c')}, dashed: float" if "x_float" in res.traces[0] else ""
    ax.set_title(f"{res.scenario.name}: 8 starts on a 10 m circle, {law}\n"
                 f"axle-midpoint paths; o start, x end, + target{sil}")
    fig.tight_layout()
    return _png(fig)


def _robot_outline(ax, pose, body, **kw):
    x, y, phi = pose
    h = np.array([-math.sin(phi), math.cos(phi)])
    n = np.array([-math.cos(phi), -math.sin(phi)])
    c = np.array([x, y])
    pts = [c + body.front * h + body.half_width * n, c + body.front * h - body.half_width * n,
           c - body.back * h - body.half_width * n, c - body.back * h + body.half_width * n]
    pts.append(pts[0])
    pts = np.array(pts)
    ax.plot(pts[:, 0], pts[:, 1], **kw)
    f = c + body.front * h
    ax.plot([f[0] - body.half_width * n[0], f[0] + body.half_width * n[0]],
            [f[1] - body.half_width * n[1], f[1] + body.half_width * n[1]], lw=2.5,
            c=kw.get("c", "k"))


def _ball(res) -> bytes:
    tr = res.traces[0]
    run = res.runs[0]
    t, x, ball = tr["t"], tr["x"], tr["ball"]
    fig = plt.figure(figsize=(12, 8))
    ax = fig.add_subplot(2, 2, (1, 3))
    W, H = tr["arena"]
    ax.plot([-W / 2, W / 2, W / 2, -W / 2, -W / 2], [-H / 2, -H / 2, H / 2, H / 2, -H / 2], c="k", lw=1)
    a, b = tr["goal"]
    ax.plot([a[0], b[0]], [a[1], b[1]], c="gold", lw=6, label="goal", solid_capstyle="butt")
    sil = "x_float" in tr
    who = f", controller {getattr(res, 'controller', 'c')}" if sil else ""
    ax.plot(x[:, 0], x[:, 1], c="C0", lw=1.2, label="robot (axle midpoint)" + who)
    ax.plot(ball[:, 0], ball[:, 1], c="C3", lw=1.5, label="ball" + who)
    if sil:
        ax.plot(tr["x_float"][:, 0], tr["x_float"][:, 1], "--", c="C2", lw=1.0,
                label=f"robot, controller float (max deviation {run['max_path_deviation_m']:.3f} m)")
        ax.plot(tr["ball_float"][:, 0], tr["ball_float"][:, 1], ":", c="C1", lw=1.2,
                label="ball, controller float")
    ax.plot(ball[0, 0], ball[0, 1], "o", c="C3", ms=8, mfc="none")
    ax.plot(ball[-1, 0], ball[-1, 1], "o", c="C3", ms=8)
    n = len(t)
    for k in np.linspace(0, n - 1, 9).astype(int):
        _robot_outline(ax, x[k, 0:3], tr["body"], c="C0", lw=0.6, alpha=0.6)
    for ev in tr["stages"]:
        k = min(int(round(ev["t"] / (t[1] - t[0]))), n - 1)
        ax.plot(x[k, 0], x[k, 1], "s", ms=4, c="k")
        ax.annotate(ev["stage"], (x[k, 0], x[k, 1]), fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    status = f"ball in goal at t = {run['t_goal']:.2f} s" if run["ball_in_goal"] else "ball NOT in goal"
    ax.set_title(f"{res.scenario.name}: push point '{tr['push_point']}', {status}")
    ax.legend(loc="lower right", fontsize=8)
    # fig. 16: the ball in the image's polar coordinates
    axp = fig.add_subplot(2, 2, 2, projection="polar")
    if len(tr["frames_t"]):
        axp.scatter(tr["bearing"] + math.pi / 2, tr["rho"], c=tr["frames_t"], s=6, cmap="viridis")
        axp.plot(tr["bearing"][0] + math.pi / 2, tr["rho"][0], "o", mfc="none", c="r", ms=9)
    axp.set_title("ball in the omni image (fig. 16): bearing, radius [px]\n"
                  "robot forward is up; colour = time", fontsize=9)
    axp.set_rmax(120)
    ax2 = fig.add_subplot(2, 2, 4)
    ft = tr["frames_t"]
    ax2.plot(ft, np.degrees(tr["bearing"]), ".", ms=2, c="C2", label="bearing [deg]")
    ax2.set_ylabel("bearing [deg]", color="C2")
    ax3 = ax2.twinx()
    ax3.plot(ft, tr["distance"], ".", ms=2, c="C1")
    ax3.set_ylabel("distance [m] (from image radius)", color="C1")
    for i, ev in enumerate(tr["stages"]):
        t_end = tr["stages"][i + 1]["t"] if i + 1 < len(tr["stages"]) else t[-1]
        ax2.axvspan(ev["t"], t_end, color=STAGE_COLOURS.get(ev["stage"], "w"), alpha=0.6, lw=0)
    ax2.set_xlabel("t [s]  (background: approach / turn / push / done)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _class_title(res) -> str:
    info = res.class_info
    law = "Lyapunov (eq. 14 generalised)" if info["law"] == "lyapunov" else \
        "computed torque (eqs. 15-16 generalised)"
    return f"{info['robot']}, {info['class']}: {res.scenario.name}, {law} on {info['tracked']}"


def _class_step(res) -> bytes:
    """Another wheel class: path of the body origin and of the tracked output, the error
    components, and the torques."""
    tr, run = res.traces[0], res.runs[0]
    sc = res.scenario
    fig = plt.figure(figsize=(12, 7))
    ax = fig.add_subplot(2, 2, (1, 3))
    x, y = tr["x"], tr["y"]
    ax.plot(x[:, 0], x[:, 1], c="C0", lw=1.2, label="body origin")
    ax.plot(y[:, 0], y[:, 1], c="C1", lw=1.2, ls="--", label="tracked output" if y.shape[1] == 2
            else "pose (x, y)")
    ax.plot(x[0, 0], x[0, 1], "o", c="k", ms=5, label="start")
    ax.plot(sc.target[0], sc.target[1], "+", c="r", ms=14, mew=2, label="target")
    for k in np.linspace(0, len(x) - 1, 9).astype(int):   # heading arrows (phi = 0 faces +y)
        ax.annotate("", xy=(x[k, 0] - 0.15 * math.sin(x[k, 2]), x[k, 1] + 0.15 * math.cos(x[k, 2])),
                    xytext=(x[k, 0], x[k, 1]), arrowprops={"arrowstyle": "->", "color": "C0"})
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8, loc="best")
    fin = run["final_tracking_error"]
    status = (f"final |e| = {fin:.3g}, max |e| = {run['max_tracking_error']:.3g}" if fin is not None
              else f"law singular at t = {run['singular_at_s']:g} s")
    ax.set_title(status, fontsize=9)
    ax2 = fig.add_subplot(2, 2, 2)
    names = ("x", "y", "phi")
    for k in range(tr["e"].shape[1]):
        ax2.plot(tr["t"], tr["e"][:, k], label=f"e_{names[k]} [{'rad' if k == 2 else 'm'}]")
    ax2.set_ylabel("error = target - output")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    ax3 = fig.add_subplot(2, 2, 4, sharex=ax2)
    tau_names = res.class_info["tau"].split("[", 1)[-1].split("]", 1)[0].split(", ")
    for k in range(tr["tau"].shape[1]):
        ax3.plot(tr["t"], tr["tau"][:, k], lw=1, label=tau_names[k] if k < len(tau_names) else None)
    ax3.set_ylabel("tau [N m]")
    ax3.set_xlabel("t [s]")
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=8)
    fig.suptitle(_class_title(res), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _png(fig)


def _class_circle(res) -> bytes:
    """Another wheel class: the 8 paths of the tracked output, and |e| over time."""
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 6.5))
    sc = res.scenario
    for j, (tr, run) in enumerate(zip(res.traces, res.runs)):
        y = tr["y"]
        c = f"C{j % 10}"
        ax.plot(y[:, 0], y[:, 1], lw=1.2, c=c)
        ax.plot(y[0, 0], y[0, 1], "o", c="k", ms=4)
        if "singular_at_s" in run:
            ax.plot(y[-1, 0], y[-1, 1], "*", c="r", ms=12)
        else:
            ax.plot(y[-1, 0], y[-1, 1], "x", c="r", ms=6)
        ax2.semilogy(tr["t"], np.maximum(tr["err"], 1e-16), c=c, lw=1,
                     label=f"start {j}" + (f": singular at {run['singular_at_s']:g} s"
                                           if "singular_at_s" in run else ""))
    ax.plot(sc.target[0], sc.target[1], "k+", ms=14)
    _circle_axes(ax)
    ax.set_title("8 starts on a 10 m circle: paths of the tracked output\n"
                 "o start, x end, * law singular, + target", fontsize=9)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("|target - output|")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7)
    fig.suptitle(_class_title(res), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _png(fig)


def render(res) -> bytes:
    """The PNG for a result, by scenario kind (and for the other wheel classes, their own)."""
    if getattr(res, "class_info", None):
        return {"step": _class_step, "circle": _class_circle}[res.scenario.kind](res)
    return {"step": _step, "circle": _circle, "ball": _ball}[res.scenario.kind](res)
