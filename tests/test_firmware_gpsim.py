"""The firmware images run whole on gpsim with their real interrupts, under load
(tools/pil/image_run.py): the motion controller on its own part (PIC18F26K22) with a
scripted PC and axis partner, the axis controller on the PIC18F4520 stand-in with a
scripted master; the axis watchdog on gpsim. The load goals (motion <= 70 % at 1 kHz with
computed torque, axis <= 50 % at 10 kHz, 0 deadline misses) are asserted (measured figures
in firmware/README.md). The axis serves every tick and keeps driving under a steady master,
its watchdog acts within 2 motion periods, and its replies, decoded from the bytes it sends,
carry what the request and the tick left."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import pic_toolchain

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools" / "pil"))




@pytest.fixture(scope="module")
def images(tmp_path_factory):
    kv = pic_toolchain()
    out = tmp_path_factory.mktemp("fw_gpsim")
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT / "firmware"), "pic",
                        f"SDCC={kv['SDCC']}", f"O={out}", "PIC_IMAGES=motion axis axis4520"],
                       capture_output=True, text=True)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    return out / "pic"


@pytest.fixture(scope="module")
def motion(images):
    import image_run
    return image_run.motion_run(images / "motion", seconds=1.0)


@pytest.fixture(scope="module")
def axis(images):
    import image_run
    return image_run.axis_run(images / "axis4520", seconds=1.0)


def test_motion_image_runs_one_second_under_load(motion):
    """1 s of the 18F26K22 with its Timer2 tick: every tick served, the PC's frames all
    received intact, the axis partner's replies parsed without a bad frame, the law in use."""
    assert motion["simulated_s"] >= 1.0
    assert motion["ticks"] >= 999 and motion["tick_misses"] == 0
    s = motion["status"]
    assert s["rx_frames"] == motion["pc_frames_sent"] > 50   # 1 s: 50 setpoints, 10 heartbeats, SET_MODE
    assert s["rx_bad_header"] == s["rx_bad_crc"] == s["rx_bad_msg"] == s["rx_noise"] == 0
    assert s["axis_rx_bad"] == 0
    # the partner's replies reach the master intact: each is taken (a period without a timeout)
    # or, when the master's SEQ has fallen behind the partner's after skipped steps, counted
    # stale; bytes garbled on the way give neither (gpsim's EUSART at BRG16 = 1, SPBRG = 15)
    if motion["deadline_misses"] == 0:
        assert s["axis_stale"] == 0 and s["axis_timeouts_r"] <= 1 and s["axis_timeouts_l"] <= 1
    else:
        assert s["axis_stale"] > 0 or s["axis_timeouts_r"] < motion["ticks"] - s["motion_skipped"] - 1
    # every period was busy: not idle (the law runs; the check of the idle measure)
    assert 0.3 < motion["cpu_load"] <= 1.0
    assert 0 <= motion["latency_min_cycles"] <= 8     # the flag-time model holds
    assert motion["isr_max_cycles"] > 0


def test_motion_load_goal(motion):
    assert motion["cpu_load"] <= 0.70 and motion["deadline_misses"] == 0


def test_axis_image_runs_one_second_under_load(axis):
    """1 s of the axis application on the 18F4520 stand-in at 10 kHz: the tick interrupt is
    entered in (almost) every period and the link interrupt reads every request byte."""
    assert axis["simulated_s"] >= 1.0
    assert axis["ticks"] >= 9900
    assert axis["request_bytes_read"] >= 11 * axis["requests_sent"] - 200   # 11 B: the request to both axes
    assert axis["duty_nonzero_writes"] > 0 and axis["replies"] > 0   # it drove and answered
    assert 0 <= axis["latency_min_cycles"] <= 8
    # the current loop runs in the tick: the longest interrupt is longer than the loop's
    # main line (every instruction of its fixed-address rendering outside the out-of-line
    # saturations, which an unconditional BRA jumps over, runs once: a cycle each at least)
    # and the vector's 12 MOVFF (6 registers saved and restored, 2 cycles each)
    import re
    asm = (ROOT / "generated" / "paper" / "c" / "wmr_asm16.h").read_text()
    body = asm[asm.index("#define WMR_CURRENT_LOOP_1_AT_ASM"):]
    body = body[:body.index("wmr__current_loop_1_A0:")]
    main_line, skip_to = 0, None
    for ln in re.findall(r'^    "(.*)\\n"', body, re.M):
        if skip_to is not None:
            skip_to = None if ln == skip_to + ":" else skip_to
        elif ln.startswith("\\tBRA\\t"):
            skip_to = ln.split("\\t")[2]
        elif ln.startswith("\\t"):
            main_line += 1
    assert 100 < main_line < 200, main_line
    assert axis["isr_max_cycles"] > main_line + 24


def test_axis_load_goal(axis):
    """The axis image's goal, <= 50 % load at 10 kHz with 0 missed ticks, at full traffic:
    every request read and answered (the last reply cut by the run's end)."""
    assert axis["cpu_load"] <= 0.50 and axis["deadline_misses"] == 0
    assert axis["replies"] >= axis["requests_sent"] - 1


def test_axis_serves_every_tick(axis):
    """No tick misses its period (each interrupt starts and ends before the next flag)."""
    assert axis["deadline_misses"] == 0 and axis["ticks"] >= 9990
    assert axis["isr_max_cycles"] < axis["motion_period_cycles"] // 10


def test_axis_keeps_driving_under_a_steady_master(axis):
    """Every request decoded in time and answered, as on the 18F4431: the bridge driven in
    most ticks, and a whole reply to every request but the last (at 250 kbaud the 18-byte
    reply takes 0.72 ms of the 1 ms period; replies = whole replies' bytes / 18)."""
    import image_run
    request_len = len(image_run.wmr_fw.al_request(0, 0, (0, 0)))
    assert axis["duty_nonzero_writes"] > 9900
    assert axis["request_bytes_read"] == request_len * axis["requests_sent"]
    assert axis["replies"] >= axis["requests_sent"] - 1     # the last one cut by the run's end


def test_axis_watchdog_on_gpsim(images):
    """The master stops after 3 requests, while the bridge is still driven: the duty written
    to the PWM is 0, and stays 0, within 2 motion periods of the last request's last byte."""
    import image_run
    r = image_run.axis_run(images / "axis4520", seconds=0.02, stop_at=0.004)
    assert r["duty_nonzero_writes"] > 0                   # it was driving before
    after = r["watchdog_duty_zero_after_cycles"]
    assert after is not None and 0 < after <= 2 * r["motion_period_cycles"], after


def test_axis_application_assembly_differs_only_in_processor_lines(images):
    """The axis application (fw_axis.c, fw_alink.c, the generated current loop) compiles to
    the same assembly for the 18F4431 and the 18F4520 stand-in, apart from the processor
    line and sdcc's statistics comments (memory percentages of the part)."""
    import re
    def body(p):
        return [ln for ln in p.read_text().splitlines()
                if not re.match(r"\s*list\s+p=18f", ln) and not ln.startswith(";")]
    for f in ("fw_axis.asm", "fw_alink.asm", "law.asm"):
        a, b = body(images / "axis" / f), body(images / "axis4520" / f)
        assert a == b, f
        assert len(a) > 100
        assert any("p=18f4431" in ln for ln in (images / "axis" / f).read_text().splitlines())


def test_axis_i_meas_scaling_on_gpsim(images):
    """The tick's assembly scales the ADC as the contract says: for driven ADC values (set in
    fw_ax.adc at the tick's entry, after the vector's read; the scripted run's ADC reads 0
    and only saturates), i_meas = round((adc - zero) MUL / 2^SHR) saturated to int16 (the
    pair gen_config derives from board.json's counts per amp for i_meas's format), and that
    within the pair's quantisation of (adc - zero) 2^F / counts_per_amp."""
    import re
    from fractions import Fraction
    import gpsim_run
    import image_run
    img = images / "axis4520"
    cfg = image_run._fw_config(img)
    board = __import__("json").loads((img.parent.parent / "gen" / "board.json").read_text())
    hdr = (ROOT / "generated" / "paper" / "c" / "wmr_control.h").read_text()
    frac = int(re.search(r"#define WMR_CURRENT_LOOP_1_I_MEAS_FRAC_0 (\d+)", hdr).group(1))
    zero, mul, shr = cfg["FW_ADC_ZERO"], cfg["FW_K_ADC_MUL_0"], cfg["FW_K_ADC_SHR_0"]
    assert zero == board["adc_zero_counts"]
    syms = gpsim_run.parse_map(str(img / "wmr_fw.map"))
    ax, tick = syms["_fw_ax"][0], syms["_fw_axis_tick_isr"][0]
    a_meas, a_adc = ax + 8, ax + 15          # offsets checked at compile time (main_axis_pic.c)
    adcs = [0, 1, 102, 103, 104, 300, 500, 511, 512, 513, 525, 700, 920, 921, 922, 1000, 1023]
    lines = image_run._setup(img / "wmr_fw.cod", image_run.AXIS, {}) + [f"break e 0x{tick:x}", "run",
                                                                        f"break w 0x{a_meas + 1:x}"]
    for a in adcs:
        lines += [f"reg(0x{a_adc:x}) = 0x{a & 0xFF:x}", f"reg(0x{a_adc + 1:x}) = 0x{a >> 8:x}", "run",
                  f"reg(0x{a_meas:x})", f"reg(0x{a_meas + 1:x})", "run"]
    text = image_run._gpsim(lines + ["quit"], 120)
    vals = [int(v, 16) for ad, v in re.findall(r"\(\$([0-9a-fA-F]+)\)\] = \$([0-9a-fA-F]+)", text)
            if int(ad, 16) in (a_meas, a_meas + 1)]
    got = [vals[i] | (vals[i + 1] << 8) for i in range(0, len(vals), 2)]
    got = [g - 0x10000 if g & 0x8000 else g for g in got]
    assert len(got) == len(adcs), text[-2000:]
    lsb = Fraction(1, 2 ** shr)
    err = abs(Fraction(mul) * lsb - Fraction(2 ** frac) / Fraction(str(board["adc_counts_per_amp"])))
    for a, g in zip(adcs, got):
        v = a - zero
        want = max(-32768, min(32767, (v * mul + (1 << (shr - 1))) >> shr))
        assert g == want, (a, g, want)
        ideal = Fraction(v * 2 ** frac) / Fraction(str(board["adc_counts_per_amp"]))
        if -32768 < want < 32767:
            assert abs(g - ideal) <= Fraction(1, 2) + abs(v) * err, (a, g, ideal)
        else:
            assert (ideal >= 32767) if want > 0 else (ideal <= -32768), (a, ideal)
    assert {min(got), max(got)} == {-32768, 32767} and len(set(got)) > 10


def _axis_replies(img, wheel: int, reverse: int, periods: int = 16, skip=(5,), corrupt=(9,)):
    """The axis image on the stand-in with a scripted master for `periods` motion periods,
    fw_ax.wheel / reverse set in RAM after start-up (the strap pins read 0 on gpsim): the
    requests sent ({seq: (i_ref pair, corrupted)}), the replies decoded from the bytes written
    to TXREG, and fw_ax's bytes at the end."""
    import math
    import re
    import gpsim_run
    import image_run
    import wmr_fw
    cfg = image_run._fw_config(img)
    P, div = cfg["FW_AX_TICK_CYCLES"], cfg["FW_MOTION_DIV"]
    syms = gpsim_run.parse_map(str(img / "wmr_fw.map"))
    ax = syms["_fw_ax"][0]
    bauds = {"MA": image_run.AXIS_LINK_BAUD}
    boot = image_run._gpsim(image_run._setup(img / "wmr_fw.cod", image_run.AXIS, bauds)
                            + [f"break w 0x{image_run.AXIS.t2con:x}", "run", "cycles", "quit"], 60)
    t0 = int(re.findall(r"(\d+) = 0x[0-9a-fA-F]+\s*$", boot, re.M)[-1]) + 1
    tmp = img / f"replies_{wheel}{reverse}.log"
    lines = image_run._setup(img / "wmr_fw.cod", image_run.AXIS, bauds) + [
        f"log on {tmp}", "log w 0xFAD", "log w 0xFBE", "log w 0xF8C", f"break c {t0 + 5000}", "run",
        f"reg(0x{ax + 19:x}) = 0x{wheel:x}", f"reg(0x{ax + 20:x}) = 0x{reverse:x}"]
    sent = {}
    for j in range(1, periods):
        if j in skip:
            continue
        i_ref = (int(4000 * math.sin(2 * math.pi * j / 50)), int(-3000 * math.cos(2 * math.pi * j / 50)))
        data = bytearray(wmr_fw.al_request(j, 1, i_ref))
        if j in corrupt:
            data[-1] ^= 0x01
        sent[j] = (i_ref, j in corrupt)
        lines += [f"break c {t0 + j * div * P + 50}", "run"] + [f"MA.tx = {b}" for b in data]
    lines += [f"break c {t0 + (periods + 1) * div * P}", "run", "log off"]     # the last one taken
    lines += [f"reg(0x{a:x})" for a in range(ax, ax + 69)] + ["quit"]
    text = image_run._gpsim(lines, 300)
    acc = image_run._parse_log(tmp)
    tmp.unlink()
    txs = [(c, v) for c, p, k, ad, v in acc if ad == 0xFAD and k == "Wrote"]
    pwm = [(c, v) for c, p, k, ad, v in acc if ad == 0xFBE and k == "Wrote"]
    latd = [(c, v) for c, p, k, ad, v in acc if ad == 0xF8C and k == "Wrote"]
    ram = {int(a, 16): int(v, 16) for a, v in re.findall(r"\(\$([0-9a-fA-F]+)\)\] = \$([0-9a-fA-F]+)", text)}
    _axis_replies.latd = latd
    return sent, txs, pwm, [ram[a] for a in range(ax, ax + 69)], cfg


@pytest.mark.parametrize("wheel,reverse", [(0, 0), (1, 1)])
def test_axis_replies_on_gpsim(images, wheel, reverse):
    """The request and the reply as the PIC's assembly takes and writes them (hal_ax_frame_check,
    hal_ax_request; the host build checks fw_axis.c's C against fw_alink.c's codec, the PIC's
    assembly is checked here): the bytes written to TXREG are whole valid reply frames of this
    wheel (but a last one still going out), each to a request sent, none to the request with
    a bad CRC; the fields: bridge on; the encoder (gpsim's Timer0 counts instruction cycles
    here) moving forward by about the cycles between two requests (backward for a reversed
    motor); i_meas the saturated scaling of the ADC's 0 (negated, saturated, for a reversed
    motor); duty 0 in the reply to the first request and to the first after 2 motion periods
    without a valid one (the bridge off until then: the axis watchdog), else the motor's duty
    is positive (its i_ref - i_meas is for every request here) and the reply's is that, negated
    for a reversed motor, with its magnitude's high byte one the ticks wrote to CCPR1L in the
    6 ticks before the reply (its slot: 1 tick after the request for axis 0, 3 for axis 1); no
    overruns; link_bad = requests missed by SEQ (the one skipped, then also the corrupted
    one) + bad frames (at least one for the corrupted one) once they happened. At the end fw_ax holds the last request's i_ref of this
    wheel (negated for a reversed motor), its SEQ and missed = 2 (the SEQ skipped and the
    corrupted one)."""
    import image_run  # noqa: F401  (puts firmware/host, wmr_fw's folder, on the path)
    import wmr_fw
    img = images / "axis4520"
    sent, txs, pwm, fx, cfg = _axis_replies(img, wheel, reverse)
    data = bytes(v for _, v in txs)
    replies = wmr_fw.al_decode_stream(data)
    assert len(replies) >= 5 and 0 <= len(data) - 18 * len(replies) < 18, (len(data), len(replies))
    # the RS-485 driver (RD2): on before each reply's first byte, off after its last one,
    # within the last two bytes' time on the line (TXREG and the shift register), one tick
    # and the tick's interrupt (its longest, 320 cycles, and its latency, 88: measured)
    # after the last write of TXREG; so off long before the other axis's slot, 2 ticks on
    de = [(c, (v >> 2) & 1) for c, v in _axis_replies.latd]
    edges = [(c, b) for i, (c, b) in enumerate(de) if i == 0 or b != de[i - 1][1]]
    byte = 10 * (cfg["FW_AX_FOSC_HZ"] // 4) // image_run.AXIS_LINK_BAUD
    for r in range(len(replies)):
        first, last = txs[18 * r][0], txs[18 * r + 17][0]
        on = [c for c, b in edges if b and c <= first]
        off = [c for c, b in edges if not b and c > last]
        assert on and (not off or off[0] > first), (r, first, edges[:8])
        assert off and last + byte <= off[0] <= last + 2 * byte + cfg["FW_AX_TICK_CYCLES"] + 320 + 88, \
            (r, last, off[:1], byte)
    zero, mul, shr = cfg["FW_ADC_ZERO"], cfg["FW_K_ADC_MUL_0"], cfg["FW_K_ADC_SHR_0"]
    im = max(-32768, min(32767, ((0 - zero) * mul + (1 << (shr - 1))) >> shr))
    if reverse:
        im = 32767 if im == -32768 else -im
    seen, prev = set(), None
    period = cfg["FW_AX_TICK_CYCLES"] * cfg["FW_MOTION_DIV"]
    for r, (ta, seq, f) in enumerate(replies):
        assert ta == 0x80 | wheel and seq in sent and not sent[seq][1] and seq not in seen, (ta, seq)
        seen.add(seq)
        assert f["flags"] == 1 and f["overruns"] == 0 and f["i_meas"] == im, f
        t_tx = txs[18 * r][0]
        valid = [k for k, (_, bad_crc) in sent.items() if k < seq and not bad_crc]
        if not valid or seq - max(valid) >= 2:
            assert f["duty"] == 0, f         # bridge off: first request, or the watchdog's 2 periods
        else:
            assert (-1 if reverse else 1) * f["duty"] > 0, f
            assert (abs(f["duty"]) >> 8) in {v for c, v in pwm if t_tx - 6000 <= c <= t_tx}, f
        if prev is not None:
            d = (f["enc"] - prev[1]) & 0xFFFF
            d = 0x10000 - d if reverse else d
            assert abs(d - (seq - prev[0]) * period) < 3000, (seq, prev, f["enc"])
        prev = (seq, f["enc"])
        bad = (seq > 5) + (seq > 9)
        assert (f["link_bad"] == bad) if bad < 2 else (f["link_bad"] >= 2), (seq, f)
    assert any(s > 9 for s in seen)                       # answered after the bad frame
    last = max(sent)
    want = sent[last][0][wheel]
    if reverse:
        want = 32767 if want == -32768 else -want
    got = fx[6] | (fx[7] << 8)
    assert (got - 0x10000 if got & 0x8000 else got) == want
    assert fx[21] == last and fx[22] == 1 and (fx[23] | (fx[24] << 8)) == 2   # SEQ 5 and 9 missed
