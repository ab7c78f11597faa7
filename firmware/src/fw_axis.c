/* fw_axis.c: the axis controller application (fw_axis.h), PIC18F4431 and host. */
#include "fw_axis.h"
#include "hal_axis.h"

/* one image serves both wheels, so both wheels' current-loop formats and ADC scales must
 * agree (they do for a robot with two equal wheels; the generator decides the formats) */
#if WMR_CURRENT_LOOP_I_REF_FRAC_0 != WMR_CURRENT_LOOP_I_REF_FRAC_1 || \
    WMR_CURRENT_LOOP_I_MEAS_FRAC_0 != WMR_CURRENT_LOOP_I_MEAS_FRAC_1 || \
    WMR_CURRENT_LOOP_DUTY_FRAC_0 != WMR_CURRENT_LOOP_DUTY_FRAC_1 || \
    WMR_CURRENT_LOOP_INTEG_FRAC_0 != WMR_CURRENT_LOOP_INTEG_FRAC_1 || \
    FW_K_ADC_MUL_0 != FW_K_ADC_MUL_1 || FW_K_ADC_SHR_0 != FW_K_ADC_SHR_1
#error "one axis image needs the same current-loop formats and ADC scale for both wheels"
#endif
#if FW_CURRENT_LOOP_I_REF_BITS != 16 || FW_CURRENT_LOOP_I_MEAS_BITS != 16 || FW_CURRENT_LOOP_DUTY_BITS != 16 || \
    WMR_CURRENT_LOOP_DUTY_FRAC_0 > 15
#error "the axis link carries i_ref, i_meas and duty as int16 (duty <= 15 fractional bits)"
#endif
#if WMR_CURRENT_LOOP_I_REF_LEN != 2 || WMR_CURRENT_LOOP_DUTY_LEN != 2
#error "the axis calls the two-wheel current loop with its wheel in both slots"
#endif
#define AX_INTEG_SAME                                                             \
    (FW_CURRENT_LOOP_INTEG_NEXT_BITS == FW_CURRENT_LOOP_INTEG_BITS &&            \
     WMR_CURRENT_LOOP_INTEG_NEXT_FRAC_0 == WMR_CURRENT_LOOP_INTEG_FRAC_0)
#if !AX_INTEG_SAME
#define FW_FIXED_GENERIC 1
#endif
#include "fw_fixed.h"

#ifndef FW_HOST
fw_axis_t fw_ax;
#endif

/* ISR's own saturation (no routine shared with the background: sdcc's pic16 code is not
 * reentrant, tools/pic_stack.py --check) */
static int16_t ax_isr_sat16(int32_t v) {
    if (v > INT16_MAX) return INT16_MAX;
    if (v < INT16_MIN) return INT16_MIN;
    return (int16_t)v;
}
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

static FW_HOST_TLS fw_current_loop_i_ref_t ax_ir[2];
static FW_HOST_TLS fw_current_loop_i_meas_t ax_im[2];
static FW_HOST_TLS fw_current_loop_integ_t ax_ig[2];
static FW_HOST_TLS fw_current_loop_duty_t ax_du[2];
static FW_HOST_TLS fw_current_loop_integ_next_t ax_in[2];

void fw_axis_tick_isr(void) {
    int32_t p;
    hal_ax_adc_read(&fw_ax.adc);
    /* i_meas = round(sat16(adc - zero) * MUL / 2^SHR), as gen_config.scale() */
    FW_MUL16_ISR(p, ax_isr_sat16((int32_t)fw_ax.adc - FW_ADC_ZERO), FW_K_ADC_MUL_0);
    p = FW_ASR32(p + ((int32_t)1 << (FW_K_ADC_SHR_0 - 1)), FW_K_ADC_SHR_0);
    fw_ax.i_meas = ax_isr_sat16(p);

    /* axis watchdog: no valid request for 2 motion periods -> bridge off */
    if (fw_ax.kick) {
        fw_ax.kick = 0;
        fw_ax.age = 0;
    } else if (fw_ax.age < FW_AXIS_TIMEOUT_TICKS) {
        fw_ax.age++;
    }
    if (fw_ax.age >= FW_AXIS_TIMEOUT_TICKS && fw_ax.on) {
        fw_ax.on = 0;
        fw_ax.tripped = 1;
    }

    if (fw_ax.on) {
        ax_ir[0] = ax_ir[1] = fw_ax.i_ref;
        ax_im[0] = ax_im[1] = fw_ax.i_meas;
        ax_ig[0] = ax_ig[1] = fw_ax.integ;
        wmr_current_loop(ax_ir, ax_im, ax_ig, ax_du, ax_in);
#if AX_INTEG_SAME
        fw_ax.integ = ax_in[0];
#else
        fw_ax.integ = FW_ARG(fw_current_loop_integ_t, FW_CURRENT_LOOP_INTEG_LO, FW_CURRENT_LOOP_INTEG_HI,
                             FW_REQ(ax_in[0], WMR_CURRENT_LOOP_INTEG_NEXT_FRAC_0, WMR_CURRENT_LOOP_INTEG_FRAC_0));
#endif
        /* int16 with F <= 15 frac bits -> Q15: |v| 2^(15 - F) < 2^31 fits, then saturate */
        fw_ax.duty = ax_isr_sat16((int32_t)((uint32_t)(int32_t)ax_du[0] << (15 - WMR_CURRENT_LOOP_DUTY_FRAC_0)));
    } else {
        fw_ax.integ = 0;
        fw_ax.duty = 0;
    }
    hal_ax_pwm_write(fw_ax.duty, fw_ax.on);

    /* the reply goes out in this axis's slot of the bus (firmware/README.md) */
    if (fw_ax.tx_wait && --fw_ax.tx_wait == 0) hal_ax_link_write(fw_ax.tx, FW_AL_REP_FRAME);
}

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
    if (fw_ax.reverse) q.i_ref = ax_neg16(q.i_ref);
    enc = hal_ax_qei_read();
    hal_ax_irq_disable();
    fw_ax.i_ref = q.i_ref;
    if (q.mode == FW_AL_MODE_ON) {
        if (!fw_ax.on) fw_ax.tripped = 0;
        fw_ax.on = 1;
    } else {
        fw_ax.on = 0;
    }
    fw_ax.kick = 1;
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
    fw_al_rep_encode(fw_ax.tx, fw_ax.wheel, seq, &r);
    hal_ax_irq_disable();
    fw_ax.tx_wait = (uint8_t)(1u + 2u * fw_ax.wheel); /* slot: axis 0 first, axis 1 after it */
    hal_ax_irq_enable();
}

void fw_axis_poll(void) {
    uint16_t c;
    while ((c = hal_ax_link_getc()) != 0u) {
        fw_al_push(&fw_ax.rx, (uint8_t)c);
        while (fw_al_poll(&fw_ax.rx))
            if (fw_ax.rx.buf[1] == (uint8_t)(FW_AL_REQ | fw_ax.wheel)) ax_request();
    }
}
