/* fw_axis.c: the axis controller application (fw_axis.h), PIC18F4431 and host. */
#include "fw_axis.h"
#include "hal_axis.h"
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
#if FW_AXIS_TIMEOUT_TICKS > 255u || FW_K_ADC_SHR_0 < 1 || FW_K_ADC_SHR_0 > 15
#error "the axis watchdog counts ticks in 8 bits; the ADC scale shifts by 1..15 (int32 bounds)"
#endif
#define AX_INTEG_SAME (WMR_CURRENT_LOOP_1_INTEG_NEXT_FRAC_0 == WMR_CURRENT_LOOP_1_INTEG_FRAC_0)
#if !AX_INTEG_SAME
#define FW_FIXED_GENERIC 1
#endif
#include "fw_fixed.h"

#ifndef FW_HOST
fw_axis_t fw_ax;
#endif

/* background's: -v saturated (a reversed motor) */
static int16_t ax_neg16(int16_t v) { return v == INT16_MIN ? INT16_MAX : (int16_t)-v; }

void fw_axis_init(void) {
    uint8_t id = hal_ax_id();
    uint8_t FW_DATA *b = (uint8_t FW_DATA *)&fw_ax;
    uint8_t n;
    for (n = (uint8_t)sizeof(fw_axis_t); n; n--) *b++ = 0;
    fw_ax.wheel = (uint8_t)(id & HAL_AX_ID_WHEEL);
    fw_ax.reverse = (uint8_t)((id & HAL_AX_ID_REVERSE) ? 1u : 0u);
    fw_ax.age = FW_AXIS_TIMEOUT_TICKS; /* bridge off until the first request */
    fw_ax.adc = FW_ADC_ZERO;
    fw_al_rx_init(&fw_ax.rx, FW_AL_REQ, FW_AL_REQ | 1u); /* both axes' requests share the bus */
}

/* the ADC differences v whose i_meas = (v MUL + 2^(SHR-1)) >> SHR fits int16: v in
 * [AX_ADC_V_LO, AX_ADC_V_HI] = [-floor((2^15 2^SHR + 2^(SHR-1)) / MUL),
 * floor((2^15 2^SHR - 2^(SHR-1) - 1) / MUL)]; outside them the result saturates */
#define AX_ADC_V_HI ((int16_t)((((int32_t)INT16_MAX << FW_K_ADC_SHR_0) + ((int32_t)1 << (FW_K_ADC_SHR_0 - 1)) - 1) / FW_K_ADC_MUL_0))
#define AX_ADC_V_LO ((int16_t)-((((int32_t)32768 << FW_K_ADC_SHR_0) + ((int32_t)1 << (FW_K_ADC_SHR_0 - 1))) / FW_K_ADC_MUL_0))

/* the current loop's output (ISR only: no scratch shared with the background) */
static FW_HOST_TLS int16_t ax_du;

/* the duty's shift to Q15: int16 with F <= 15 fractional bits, saturated */
#define AX_DUTY_SHL (15 - WMR_CURRENT_LOOP_1_DUTY_FRAC_0)

void fw_axis_tick_isr(void) {
    int32_t p;
    int16_t v;
    fw_ax.ticks++;
#if !HAL_AX_TICK_IO_IN_VECTOR
    hal_ax_adc_read(&fw_ax.adc);
#endif
    /* i_meas = round((adc - zero) * MUL / 2^SHR), saturated, as gen_config.scale(): the
     * difference is clamped first to where the result fits int16 (AX_ADC_V_LO/HI), so the
     * rounded 16x16 -> 32 product needs no 32-bit saturation */
    v = (int16_t)(uint16_t)(fw_ax.adc - (uint16_t)FW_ADC_ZERO);
    if (v > AX_ADC_V_HI) {
        fw_ax.i_meas = INT16_MAX;
    } else if (v < AX_ADC_V_LO) {
        fw_ax.i_meas = INT16_MIN;
    } else {
        FW_MUL16_ISR(p, v, FW_K_ADC_MUL_0);
        fw_ax.i_meas = (int16_t)FW_ASR32(p + ((int32_t)1 << (FW_K_ADC_SHR_0 - 1)), FW_K_ADC_SHR_0);
    }

    /* axis watchdog: no valid request for 2 motion periods -> bridge off; a request's age
     * starts at the tick in which its last byte was taken (fw_axis_poll) */
    if (fw_ax.kick) {
        fw_ax.kick = 0;
        fw_ax.age = (uint8_t)(fw_ax.ticks - fw_ax.stamp);
    } else if (fw_ax.age < FW_AXIS_TIMEOUT_TICKS) {
        fw_ax.age++;
    }
    if (fw_ax.age >= FW_AXIS_TIMEOUT_TICKS && fw_ax.on) {
        fw_ax.on = 0;
        fw_ax.tripped = 1;
    }

    if (fw_ax.on) {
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
        /* duty -> Q15: a 16-bit shift left by 15 - F, saturated */
        v = ax_du;
        if (v > (int16_t)(INT16_MAX >> AX_DUTY_SHL)) {
            fw_ax.duty = INT16_MAX;
        } else if (v < (int16_t)(INT16_MIN >> AX_DUTY_SHL)) {
            fw_ax.duty = INT16_MIN;
        } else {
            fw_ax.duty = (int16_t)(uint16_t)((uint16_t)v << AX_DUTY_SHL);
        }
    } else {
        fw_ax.integ = 0;
        fw_ax.duty = 0;
    }
#if !HAL_AX_TICK_IO_IN_VECTOR
    hal_ax_pwm_write(fw_ax.duty, fw_ax.on);
#endif

    /* the reply goes out in this axis's slot of the bus (firmware/README.md) */
    if (fw_ax.tx_wait && --fw_ax.tx_wait == 0) hal_ax_link_write(fw_ax.tx, FW_AL_REP_FRAME);
}

#if HAL_AX_TICK_IO_IN_VECTOR
#define AX_TX_BUSY() HAL_AX_PIC_LINK_BUSY()
#else
#define AX_TX_BUSY() 0 /* the host's link takes a reply at once */
#endif

/* a valid request for this axis: take i_ref and mode, build the reply */
static void ax_request(void) {
    fw_al_req_t q;
    fw_al_rep_t r;
    uint8_t seq = fw_ax.rx.buf[2];
    uint16_t enc;
    fw_al_req_decode(&fw_ax.rx, &q);
    if (fw_ax.have_seq) fw_ax.missed = (uint16_t)(fw_ax.missed + (uint8_t)(seq - fw_ax.last_seq - 1u)); /* mod 256 */
    fw_ax.have_seq = 1;
    fw_ax.last_seq = seq;
    if (fw_ax.reverse) q.i_ref[fw_ax.wheel] = ax_neg16(q.i_ref[fw_ax.wheel]);
    enc = hal_ax_qei_read();
    hal_ax_irq_disable();
    fw_ax.i_ref = q.i_ref[fw_ax.wheel];
    if (q.mode == FW_AL_MODE_ON) {
        if (!fw_ax.on) fw_ax.tripped = 0;
        fw_ax.on = 1;
    } else {
        fw_ax.on = 0;
    }
    fw_ax.kick = 1;
    fw_ax.stamp = fw_ax.rx_ticks;
    r.flags = (uint8_t)((fw_ax.on ? FW_AL_BRIDGE_ON : 0u) | (fw_ax.tripped ? FW_AL_WD_TRIPPED : 0u));
    r.i_meas = fw_ax.i_meas;
    r.duty = fw_ax.duty;
    r.overruns = fw_ax.overruns;
    hal_ax_irq_enable();
    if (fw_ax.reverse) {
        enc = (uint16_t)(0u - enc);
        r.i_meas = ax_neg16(r.i_meas);
        r.duty = ax_neg16(r.duty);
    }
    r.enc = enc;
    r.link_bad = (uint16_t)(fw_ax.rx.bad + fw_ax.missed);
    /* the previous reply still going out (the stand-in's slow link): this request gets no
     * reply rather than one written over the bytes being sent */
    if (AX_TX_BUSY()) return;
    fw_al_rep_encode(fw_ax.tx, fw_ax.wheel, seq, &r);
    hal_ax_irq_disable();
    fw_ax.tx_wait = (uint8_t)(1u + 2u * fw_ax.wheel); /* slot: axis 0 first, axis 1 after it */
    hal_ax_irq_enable();
}

/* c = the next link byte (0x100 | byte) or 0, and fw_ax.rx_ticks = the tick count when it
 * arrived: on the PIC the link interrupt's (hal_axis_pic.h); on the host the bytes of a
 * tick are taken in that tick */
#if HAL_AX_TICK_IO_IN_VECTOR
#define AX_LINK_GETC(c) HAL_AX_PIC_LINK_GETC(c, fw_ax.rx_ticks)
#else
#define AX_LINK_GETC(c) ((fw_ax.rx_ticks = fw_ax.ticks), ((c) = hal_ax_link_getc()))
#endif

void fw_axis_poll(void) {
    uint16_t c;
    for (;;) {
        AX_LINK_GETC(c);
        if (c == 0u) break;
        fw_al_push(&fw_ax.rx, (uint8_t)c);
        /* fw_al_poll would return 0 and change nothing: the candidate's sync byte and TA were
         * accepted when it held 2 bytes (fw_al_poll ran to 0 after every byte since), no
         * frame is waiting to be dropped, and the request is not complete yet */
        if (fw_ax.rx.cons == 0u && fw_ax.rx.n > 2u && fw_ax.rx.n < FW_AL_REQ_FRAME) continue;
        while (fw_al_poll(&fw_ax.rx))
            ax_request(); /* the request to both axes */
    }
}
