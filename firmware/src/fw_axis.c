/* fw_axis.c: the axis controller application (fw_axis.h), PIC18F4431 and host. */
#include "fw_axis.h"
#include "hal_axis.h"
#ifdef FW_HOST
#include <assert.h>             /* ax_request checks its in-place codec against fw_alink.c */
#endif
#if HAL_AX_TICK_IO_IN_VECTOR
#include "hal_axis_pic.h"       /* the link ring, read in line (fw_axis_poll) */
#endif

/* one image serves both wheels with the one-wheel current loop (current_loop_1): its
 * formats must be both wheels' formats of the two-wheel current_loop, which the link and
 * the motion controller use, and the ADC scale the same (they are for a robot with two
 * equal wheels; the generator decides the formats) */
#define AX_SAME_FRAC(ARG)                                                          \
    (WMR_CURRENT_LOOP_1_##ARG##_FRAC_0 == WMR_CURRENT_LOOP_##ARG##_FRAC_0 &&      \
     WMR_CURRENT_LOOP_1_##ARG##_FRAC_0 == WMR_CURRENT_LOOP_##ARG##_FRAC_1)
#if !AX_SAME_FRAC(I_REF) || !AX_SAME_FRAC(I_MEAS) || !AX_SAME_FRAC(DUTY) || !AX_SAME_FRAC(INTEG) || \
    !AX_SAME_FRAC(INTEG_NEXT) || FW_K_ADC_MUL_0 != FW_K_ADC_MUL_1 || FW_K_ADC_SHR_0 != FW_K_ADC_SHR_1
#error "one axis image needs current_loop_1 in both wheels' current_loop formats and one ADC scale"
#endif
#if FW_CURRENT_LOOP_I_REF_BITS != 16 || FW_CURRENT_LOOP_I_MEAS_BITS != 16 || FW_CURRENT_LOOP_DUTY_BITS != 16 || \
    FW_CURRENT_LOOP_1_I_REF_BITS != 16 || FW_CURRENT_LOOP_1_I_MEAS_BITS != 16 ||                       \
    FW_CURRENT_LOOP_1_INTEG_BITS != 16 || FW_CURRENT_LOOP_1_DUTY_BITS != 16 ||                         \
    FW_CURRENT_LOOP_1_INTEG_NEXT_BITS != 16 || WMR_CURRENT_LOOP_1_DUTY_FRAC_0 > 15 ||                  \
    FW_CURRENT_LOOP_INTEG_BITS != 16
#error "the axis link carries i_ref, i_meas and duty as int16 (duty <= 15 fractional bits)"
#endif
#if WMR_CURRENT_LOOP_1_I_REF_LEN != 1 || WMR_CURRENT_LOOP_1_DUTY_LEN != 1 || WMR_CURRENT_LOOP_I_REF_LEN != 2
#error "the axis calls the one-wheel current loop of a two-wheel robot"
#endif
#if 2 * FW_MOTION_DIV > 255 || FW_K_ADC_SHR_0 < 1 || FW_K_ADC_SHR_0 > 15
#error "the axis watchdog counts ticks in 8 bits; the ADC scale shifts by 1..15 (int32 bounds)"
#endif
#if FW_AL_REQ_FRAME != 11u || FW_AL_REP_FRAME != 18u || FW_AL_HDR != 3u || FW_AL_CRC != 4u
#error "ax_request reads the request and writes the reply in fw_alink.h's layout: update it"
#endif
#define AX_INTEG_SAME (WMR_CURRENT_LOOP_1_INTEG_NEXT_FRAC_0 == WMR_CURRENT_LOOP_1_INTEG_FRAC_0)
#if !AX_INTEG_SAME
#define FW_FIXED_GENERIC 1
#endif
#include "fw_fixed.h"

#ifndef FW_HOST
fw_axis_t fw_ax;
#endif

void fw_axis_init(void) {
    uint8_t id = hal_ax_id();
    uint8_t FW_DATA *b = (uint8_t FW_DATA *)&fw_ax;
    uint8_t n;
    for (n = (uint8_t)sizeof(fw_axis_t); n != 0u; n--) {
        *b = 0u;
        b++;
    }
    fw_ax.wheel = (uint8_t)(id & HAL_AX_ID_WHEEL);
    fw_ax.reverse = ((id & HAL_AX_ID_REVERSE) != 0u) ? 1u : 0u;
    fw_ax.age = FW_AXIS_TIMEOUT_TICKS; /* bridge off until the first request */
    fw_ax.adc = FW_ADC_ZERO;
    fw_al_rx_init(&fw_ax.rx, FW_AL_REQ, FW_AL_REQ | 1u); /* both axes' requests share the bus */
}

#if ((32767 << FW_K_ADC_SHR_0) + (1 << (FW_K_ADC_SHR_0 - 1)) - 1) / FW_K_ADC_MUL_0 > 32767 || \
    ((32768 << FW_K_ADC_SHR_0) + (1 << (FW_K_ADC_SHR_0 - 1))) / FW_K_ADC_MUL_0 > 32768
#error "the ADC scale must be able to saturate i_meas (|v MUL| >> SHR beyond int16 for some int16 v)"
#endif

/* the tick: this C on the host; on the PIC the HAL's assembly of the same steps
 * (hal_axis_pic.h: HAL_AX_PIC_TICK_BODY_ASM, in main_axis_pic.c) */
#if !HAL_AX_TICK_IO_IN_VECTOR
/* the ADC differences v whose i_meas = (v MUL + 2^(SHR-1)) >> SHR fits int16: v in
 * [-AX_ADC_V_NEG, AX_ADC_V_POS] = [-floor((2^15 2^SHR + 2^(SHR-1)) / MUL),
 * floor((2^15 2^SHR - 2^(SHR-1) - 1) / MUL)] (both within int16: checked above); outside
 * them the result saturates. Compared as u = v + 2^15 (mod 2^16), which keeps int16's
 * order, against AX_ADC_U_LO/HI, so that the bounds are unsigned constant expressions */
#define AX_ADC_SHR ((uint8_t)FW_K_ADC_SHR_0)
#define AX_ADC_V_POS (((0x7FFFuL << AX_ADC_SHR) + (1uL << (AX_ADC_SHR - 1u)) - 1uL) / (uint32_t)FW_K_ADC_MUL_0)
#define AX_ADC_V_NEG (((0x8000uL << AX_ADC_SHR) + (1uL << (AX_ADC_SHR - 1u))) / (uint32_t)FW_K_ADC_MUL_0)
#define AX_ADC_U_HI ((uint16_t)(0x8000uL + AX_ADC_V_POS))
#define AX_ADC_U_LO ((uint16_t)(0x8000uL - AX_ADC_V_NEG))
/* the duty's shift to Q15: int16 with F <= 15 fractional bits, saturated */
#define AX_DUTY_SHL (15u - (uint8_t)WMR_CURRENT_LOOP_1_DUTY_FRAC_0)

void fw_axis_tick_isr(void) {
    /* the current loop's output (ISR only: no scratch shared with the background) */
    static FW_HOST_TLS int16_t ax_du;
    int32_t p;
    int16_t v;
    uint16_t u;
    fw_ax.ticks++;
    hal_ax_adc_read(&fw_ax.adc);
    /* i_meas = round((adc - zero) * MUL / 2^SHR), saturated, as gen_config.scale(): the
     * difference is clamped first to where the result fits int16 (AX_ADC_U_LO/HI), so the
     * rounded 16x16 -> 32 product needs no 32-bit saturation */
    u = (uint16_t)(fw_ax.adc - (uint16_t)FW_ADC_ZERO);
    v = (int16_t)u;
    u = (uint16_t)(u ^ 0x8000u);
    if (u > AX_ADC_U_HI) {
        fw_ax.i_meas = INT16_MAX;
    } else if (u < AX_ADC_U_LO) {
        fw_ax.i_meas = INT16_MIN;
    } else {
        FW_MUL16_ISR(p, v, FW_K_ADC_MUL_0);
        fw_ax.i_meas = (int16_t)FW_ASR32(p + ((int32_t)1 << (FW_K_ADC_SHR_0 - 1)), FW_K_ADC_SHR_0);
    }

    /* axis watchdog: no valid request for 2 motion periods -> bridge off; a request's age
     * starts at the tick in which its last byte was taken (fw_axis_poll) */
    if (fw_ax.kick != 0u) {
        fw_ax.kick = 0u;
        fw_ax.age = (uint8_t)(fw_ax.ticks - fw_ax.stamp);
    } else if (fw_ax.age < FW_AXIS_TIMEOUT_TICKS) {
        fw_ax.age++;
    } else {
        /* timed out already: the age stays */
    }
    if ((fw_ax.age >= FW_AXIS_TIMEOUT_TICKS) && (fw_ax.on != 0u)) {
        fw_ax.on = 0u;
        fw_ax.tripped = 1u;
    }

    if (fw_ax.on != 0u) {
        /* this wheel's current loop; integ is read before integ_next is written (the
         * generated code loads every input before its first store) */
#if AX_INTEG_SAME
        wmr_current_loop_1(&fw_ax.i_ref, &fw_ax.i_meas, &fw_ax.integ, &ax_du, &fw_ax.integ);
#else
        {
            static FW_HOST_TLS fw_current_loop_1_integ_next_t in;
            wmr_current_loop_1(&fw_ax.i_ref, &fw_ax.i_meas, &fw_ax.integ, &ax_du, &in);
            fw_ax.integ = FW_ARG(fw_current_loop_integ_t, FW_CURRENT_LOOP_INTEG_LO, FW_CURRENT_LOOP_INTEG_HI,
                                 FW_REQ(in, WMR_CURRENT_LOOP_1_INTEG_NEXT_FRAC_0, WMR_CURRENT_LOOP_1_INTEG_FRAC_0));
        }
#endif
        /* duty -> Q15: a 16-bit shift left by 15 - F, saturated; the bounds INT16_MAX >> S
         * and INT16_MIN >> S compared in unsigned form (u = v + 2^15 mod 2^16 keeps int16's
         * order) */
        v = ax_du;
        u = (uint16_t)((uint16_t)v ^ 0x8000u);
        if (u > (uint16_t)(0x8000u | (0x7FFFu >> AX_DUTY_SHL))) {
            fw_ax.duty = INT16_MAX;
        } else if (u < (uint16_t)(0x8000u - (0x8000u >> AX_DUTY_SHL))) {
            fw_ax.duty = INT16_MIN;
        } else {
            fw_ax.duty = (int16_t)(uint16_t)((uint16_t)v << AX_DUTY_SHL);
        }
    } else {
        fw_ax.integ = 0;
        fw_ax.duty = 0;
    }
    hal_ax_pwm_write(fw_ax.duty, fw_ax.on);

    /* the reply goes out in this axis's slot of the bus (firmware/README.md) */
    if (fw_ax.tx_wait != 0u) {
        fw_ax.tx_wait--;
        if (fw_ax.tx_wait == 0u) {
            hal_ax_link_write(fw_ax.tx, FW_AL_REP_FRAME);
        }
    }
}
#endif

/* a valid request (to both axes): take mode and this wheel's i_ref, build the reply. The
 * request is read and the reply written in place, byte by byte in fw_alink.c's layout
 * (fw_alink.h: TA = FW_AL_REQ | mode, i16 i_ref[2]; u8 flags, u16 enc, i16 i_meas,
 * i16 duty, u16 overruns, u16 link_bad, all little-endian): sdcc's code for
 * fw_al_req_decode / fw_al_rep_encode through their pointers cost ~1 100 cycles a reply.
 * The host build checks both against the codec. On the PIC the HAL's assembly does the
 * same steps (hal_axis_pic.h: hal_ax_request; sdcc's code of this C saved 13 registers),
 * skipping the reply while the previous one is still going out (the stand-in's slow link:
 * no reply rather than one written over the bytes being sent); the host's link takes a
 * reply at once. */
#if HAL_AX_TICK_IO_IN_VECTOR
#define AX_REQUEST hal_ax_request
#else
#define AX_REQUEST ax_request
/* background's: -v saturated (a reversed motor) */
static int16_t ax_neg16(int16_t v) { return (v == INT16_MIN) ? INT16_MAX : (int16_t)-v; }

static void ax_request(void) {
    uint8_t seq = fw_ax.rx.buf[2];
    uint8_t mode = (uint8_t)(fw_ax.rx.buf[1] & FW_AL_MODE_ON);
    int16_t i_ref;
    uint8_t fl;
    int16_t im;
    int16_t du;
    uint16_t ov;
    uint16_t enc;
    uint16_t lb;
    uint32_t c;
#ifdef FW_HOST
    fw_al_req_t q;
    fw_al_rep_t r;
    uint8_t chk[FW_AL_REP_FRAME];
    uint8_t i;
#endif
    if (fw_ax.wheel != 0u) { /* this wheel's element of i_ref[2], at fixed offsets */
        i_ref = (int16_t)(uint16_t)((uint16_t)fw_ax.rx.buf[5] | ((uint16_t)fw_ax.rx.buf[6] << 8u));
    } else {
        i_ref = (int16_t)(uint16_t)((uint16_t)fw_ax.rx.buf[3] | ((uint16_t)fw_ax.rx.buf[4] << 8u));
    }
#ifdef FW_HOST
    fw_al_req_decode(&fw_ax.rx, &q);
    assert((q.mode == mode) && (q.i_ref[fw_ax.wheel] == i_ref));
#endif
    if (fw_ax.have_seq != 0u) {
        fw_ax.missed = (uint16_t)(fw_ax.missed + (uint8_t)(seq - fw_ax.last_seq - 1u)); /* mod 256 */
    }
    fw_ax.have_seq = 1u;
    fw_ax.last_seq = seq;
    if (fw_ax.reverse != 0u) {
        i_ref = ax_neg16(i_ref);
    }
    enc = hal_ax_qei_read();
    hal_ax_irq_disable();
    fw_ax.i_ref = i_ref;
    if (mode == FW_AL_MODE_ON) {
        if (fw_ax.on == 0u) {
            fw_ax.tripped = 0u;
        }
        fw_ax.on = 1u;
    } else {
        fw_ax.on = 0u;
    }
    fw_ax.kick = 1u;
    fw_ax.stamp = fw_ax.rx_ticks;
    fl = (uint8_t)(((fw_ax.on != 0u) ? FW_AL_BRIDGE_ON : 0u) | ((fw_ax.tripped != 0u) ? FW_AL_WD_TRIPPED : 0u));
    im = fw_ax.i_meas;
    du = fw_ax.duty;
    ov = fw_ax.overruns;
    hal_ax_irq_enable();
    if (fw_ax.reverse != 0u) {
        enc = (uint16_t)(0u - enc);
        im = ax_neg16(im);
        du = ax_neg16(du);
    }
    lb = (uint16_t)(fw_ax.rx.bad + fw_ax.missed);
    {
        fw_ax.tx[0] = FW_AL_SYNC;
        fw_ax.tx[1] = (uint8_t)(FW_AL_REP | fw_ax.wheel);
        fw_ax.tx[2] = seq;
        fw_ax.tx[3] = fl;
        fw_ax.tx[4] = (uint8_t)enc;
        fw_ax.tx[5] = (uint8_t)(enc >> 8u);
        fw_ax.tx[6] = (uint8_t)(uint16_t)im;
        fw_ax.tx[7] = (uint8_t)((uint16_t)im >> 8u);
        fw_ax.tx[8] = (uint8_t)(uint16_t)du;
        fw_ax.tx[9] = (uint8_t)((uint16_t)du >> 8u);
        fw_ax.tx[10] = (uint8_t)ov;
        fw_ax.tx[11] = (uint8_t)(ov >> 8u);
        fw_ax.tx[12] = (uint8_t)lb;
        fw_ax.tx[13] = (uint8_t)(lb >> 8u);
        c = fw_crc32(&fw_ax.tx[1], (uint8_t)(FW_AL_REP_FRAME - 1u - FW_AL_CRC));
        fw_ax.tx[14] = (uint8_t)c;
        fw_ax.tx[15] = (uint8_t)(c >> 8u);
        fw_ax.tx[16] = (uint8_t)(c >> 16u);
        fw_ax.tx[17] = (uint8_t)(c >> 24u);
#ifdef FW_HOST
        r.flags = fl;
        r.enc = enc;
        r.i_meas = im;
        r.duty = du;
        r.overruns = ov;
        r.link_bad = lb;
        (void)fw_al_rep_encode(chk, fw_ax.wheel, seq, &r);
        for (i = 0u; i < FW_AL_REP_FRAME; i++) {
            assert(chk[i] == fw_ax.tx[i]);
        }
#endif
        hal_ax_irq_disable();
        fw_ax.tx_wait = (uint8_t)(1u + (2u * fw_ax.wheel)); /* slot: axis 0 first, axis 1 after it */
        hal_ax_irq_enable();
    }
}
#endif

/* the link's receive ring: on the PIC the link interrupt's (hal_axis_pic.h), on the host
 * fw_ax's own, filled from hal_ax_link_getc() at the start of fw_axis_poll with the tick
 * in which each byte was taken. Bytes [tail, head) are waiting, each with its tick. */
#if HAL_AX_TICK_IO_IN_VECTOR
#define AX_RING ax_rx_buf
#define AX_RING_TICK ax_rx_tick
#define AX_RING_HEAD ax_rx_head
#define AX_RING_TAIL ax_rx_tail
#define AX_RING_MASK AX_RX_MASK
#else
#define AX_RING fw_ax.ring
#define AX_RING_TICK fw_ax.ring_tick
#define AX_RING_HEAD fw_ax.ring_head
#define AX_RING_TAIL fw_ax.ring_tail
#define AX_RING_MASK FW_AXIS_RING_MASK

/* host: move the link's waiting bytes into the ring while it has room */
static void ax_ring_fill(void) {
    uint8_t h = fw_ax.ring_head;
    uint8_t h1 = (uint8_t)((h + 1u) & FW_AXIS_RING_MASK);
    uint16_t c = 0u;
    if (h1 != fw_ax.ring_tail) {
        c = hal_ax_link_getc();
    }
    while (c != 0u) {
        fw_ax.ring[h] = (uint8_t)c;
        fw_ax.ring_tick[h] = fw_ax.ticks;
        h = h1;
        h1 = (uint8_t)((h + 1u) & FW_AXIS_RING_MASK);
        c = 0u;
        if (h1 != fw_ax.ring_tail) {
            c = hal_ax_link_getc();
        }
    }
    fw_ax.ring_head = h;
}
#endif

/* bytes still needed before the receiver can hold a whole request: the rest of the
 * candidate whose header passed, else a whole request frame (fw_al_poll returned 0 last) */
static uint8_t ax_need(void) {
    uint8_t need = fw_ax.rx.len;
    if (need == 0u) {
        need = FW_AL_REQ_FRAME;
    }
    return (uint8_t)(need - fw_ax.rx.n);
}

#if !HAL_AX_TICK_IO_IN_VECTOR
/* 1 if the CRC over f[1 ..] (TA .. payload of a request frame) equals the one stored after
 * it (little-endian), which is what fw_al_poll's residue test checks */
static uint8_t ax_crc_ok(const uint8_t FW_DATA *f) {
    uint32_t c = fw_crc32(&f[1], (uint8_t)(FW_AL_REQ_FRAME - 1u - FW_AL_CRC));
    const uint8_t FW_DATA *e = &f[FW_AL_REQ_FRAME - FW_AL_CRC];
    return ((e[0] == (uint8_t)c) && (e[1] == (uint8_t)(c >> 8)) && (e[2] == (uint8_t)(c >> 16)) &&
            (e[3] == (uint8_t)(c >> 24))) ? 1u : 0u;
}

/* the receiver holds nothing and a request frame's worth of bytes waits at ring index t: 1
 * if they are a valid frame that the receiver accepts (sync, TA in its range, ax_crc_ok),
 * taken whole (its SEQ and payload into fw_ax.rx.buf, where ax_request reads them) and
 * answered if it is this axis's request; 0 (nothing changed but the receiver's empty
 * buffer) to leave them to fw_al_poll. A frame that does not wrap round the ring is checked
 * where it lies; one that does is copied first. */
static uint8_t ax_frame_at(uint8_t t) {
    uint8_t FW_DATA *d = fw_ax.rx.buf;
    const uint8_t FW_DATA *f = d;
    uint8_t i;
    uint8_t k;
    uint8_t ok = 0u;
    uint8_t ta = AX_RING[(uint8_t)((t + 1u) & AX_RING_MASK)];
    if ((AX_RING[t] == FW_AL_SYNC) && (ta >= fw_ax.rx.ta_lo) && (ta <= fw_ax.rx.ta_hi)) {
        if (t <= (uint8_t)(AX_RING_MASK + 1u - FW_AL_REQ_FRAME)) {
            f = &AX_RING[t];
        } else {
            k = t;
            for (i = 0u; i < FW_AL_REQ_FRAME; i++) {
                d[i] = AX_RING[k];
                k = (uint8_t)((k + 1u) & AX_RING_MASK);
            }
        }
        ok = ax_crc_ok(f);
    }
    if (ok != 0u) {
        if (f != d) {
            for (i = 1u; i < (uint8_t)(FW_AL_REQ_FRAME - FW_AL_CRC); i++) {
                d[i] = f[i];
            }
        }
        fw_ax.rx_ticks = AX_RING_TICK[(uint8_t)((t + (FW_AL_REQ_FRAME - 1u)) & AX_RING_MASK)];
        AX_REQUEST(); /* the request to both axes (TA = FW_AL_REQ | mode) */
    }
    return ok;
}
#endif

#if HAL_AX_TICK_IO_IN_VECTOR
/* ax_frame_at on the PIC: the frame is checked by the HAL's assembly (hal_axis_pic.h: the
 * same checks on its bytes copied into fw_ax.rx.buf, rx_ticks set as ax_frame_at does;
 * sdcc's prologue of ax_frame_at alone saved 9 registers) */
static uint8_t ax_frame_take(uint8_t t) {
    uint8_t ok;
    ax_fc_w[0] = t;
    hal_ax_frame_check();
    ok = ax_fc_w[1];
    if (ok != 0u) {
        AX_REQUEST(); /* the request to both axes (TA = FW_AL_REQ | mode) */
    }
    return ok;
}
#define AX_FRAME_TAKE ax_frame_take
#else
#define AX_FRAME_TAKE ax_frame_at
#endif

/* the waiting bytes from ring index t0, n0 of them (at least ax_need()), request by
 * request */
static void ax_frames(uint8_t t0, uint8_t n0) {
    uint8_t t = t0;
    uint8_t avail = n0;
    uint8_t k;
    uint8_t FW_DATA *d;
    while (avail >= ax_need()) {
        if ((fw_ax.rx.n == 0u) && (AX_FRAME_TAKE(t) != 0u)) {
            t = (uint8_t)((t + FW_AL_REQ_FRAME) & AX_RING_MASK);
            avail = (uint8_t)(avail - FW_AL_REQ_FRAME);
        } else {
            /* the receiver's next run: what it takes before it must look again */
            k = FW_AL_ROOM(fw_ax.rx);
            d = FW_AL_END(fw_ax.rx);
            fw_ax.rx.n = (uint8_t)(fw_ax.rx.n + k);
            avail = (uint8_t)(avail - k);
            for (; k != 0u; k--) {
                *d = AX_RING[t];
                d++;
                fw_ax.rx_ticks = AX_RING_TICK[t];
                t = (uint8_t)((t + 1u) & AX_RING_MASK);
            }
            while (fw_al_poll(&fw_ax.rx) != 0u) {
                AX_REQUEST(); /* the request to both axes */
            }
        }
        AX_RING_TAIL = t;
    }
}

/* the idle pass reads the ring's index once and returns while a whole request cannot be
 * there yet (tools/pil/image_run.py counts such passes as idle) */
void fw_axis_poll(void) {
    uint8_t t;
    uint8_t avail;
#if !HAL_AX_TICK_IO_IN_VECTOR
    ax_ring_fill();
#endif
    t = AX_RING_TAIL;
    avail = (uint8_t)((uint8_t)(AX_RING_HEAD - t) & AX_RING_MASK);
#if HAL_AX_TICK_IO_IN_VECTOR
    /* PIC: a request at the tail with the receiver empty (the usual case) taken here, without
     * ax_frames' loop (what ax_frames does first) */
    if ((avail >= FW_AL_REQ_FRAME) && (fw_ax.rx.n == 0u) && (AX_FRAME_TAKE(t) != 0u)) {
        t = (uint8_t)((t + FW_AL_REQ_FRAME) & AX_RING_MASK);
        avail = (uint8_t)(avail - FW_AL_REQ_FRAME);
        AX_RING_TAIL = t;
    }
#endif
    if (avail >= ax_need()) {
        ax_frames(t, avail);
    }
}
