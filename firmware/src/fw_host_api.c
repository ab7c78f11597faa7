/* fw_host_api.c: simulated timer and the host API of fw_host_api.h: one motion controller
 * and two axis controllers (their application code unchanged) joined by the axis link's
 * real frames, per instance. Time advances in current-loop ticks. */
#include <assert.h>
#include <string.h>
#include "fw_app.h"
#include "fw_axis.h"
#include "fw_host_api.h"
#include "hal.h"
#include "hal_axis.h"
#include "hal_host.h"
#include "fw_fixed.h"

/* one robot: its motion controller, two axis controllers and their simulated hardware */
typedef struct {
    uint32_t now;
    uint32_t motion_cost;
    uint32_t msgs;
    uint32_t trace_n;
    uint8_t trace_on;
    uint8_t div;
} sim_t;

typedef struct {                  /* everything the firmware keeps between calls */
    fw_app_inst_t app;
    hal_host_inst_t hal;
    fw_axis_t ax[2];
    sim_t sm;
} wmr_fw_state_t;

struct wmr_fw {
    wmr_fw_state_t s;
    void (*msg_hook)(const fw_msg_t *m);
    uint32_t trace_tick[HAL_HOST_TRACE_MAX];
    uint8_t trace_ev[HAL_HOST_TRACE_MAX];
};

/* the instance being run by this thread; the firmware's pointers into it */
static FW_HOST_TLS wmr_fw_t *cur;
FW_HOST_TLS fw_app_inst_t *fw_app_cur;
FW_HOST_TLS fw_proto_inst_t *fw_proto_cur;
FW_HOST_TLS fw_axis_t *fw_ax_cur;
#define sim (cur->s.sm)
#define ax_inst (cur->s.ax)

/* every API entry: run instance w on this thread */
static void enter(wmr_fw_t *w) {
    cur = w;
    fw_app_cur = &w->s.app;
    fw_proto_cur = &w->s.app.proto;
    hal_inst_cur = &w->s.hal;
    fw_ax_cur = &w->s.ax[0];
    hal_ax_cur = &w->s.hal.ax[0];
}

static void ax_select(uint8_t k) {
    fw_ax_cur = &ax_inst[k];
    hal_ax_cur = &hal_ax_host[k];
}

#define FW_REQ_EXT(v, F) FW_REQ((v), (F), FW_WIRE_FRAC) /* to Q16 */

/* 1 if both axes' bridges are enabled */
static uint8_t both_enabled(void) {
    return ((hal_ax_host[0].pwm_enable != 0u) && (hal_ax_host[1].pwm_enable != 0u)) ? 1u : 0u;
}


void fw_host_trace(uint8_t ev) {
    if (sim.trace_on && sim.trace_n < HAL_HOST_TRACE_MAX) {
        cur->trace_tick[sim.trace_n] = sim.now;
        cur->trace_ev[sim.trace_n] = ev;
        sim.trace_n++;
    }
}

void fw_host_on_msg(const fw_msg_t *m) {
    sim.msgs++;
    if (cur->msg_hook != NULL) {
        cur->msg_hook(m);
    }
}

/* one current-loop tick: both axes' timer interrupts, and every FW_MOTION_DIV-th tick
 * the motion controller's (which runs at motion_hz) */
static void isr(void) {
    uint8_t k;
    assert(!hal_host.irq_off && !hal_host.in_isr);
    fw_host_trace(FW_EV_CURRENT);
    for (k = 0; k < 2u; k++) {
        ax_select(k);
        assert(!hal_ax_cur->irq_off);
        fw_axis_tick_isr();
    }
    if (++sim.div >= FW_MOTION_DIV) {
        sim.div = 0;
        hal_host.in_isr = 1;
        fw_tick_isr();
        hal_host.in_isr = 0;
    }
}

/* the axes' main loops (their own processors: they run on while the motion step does) */
static void axes_background(void) {
    uint8_t k;
    for (k = 0; k < 2u; k++) {
        ax_select(k);
        fw_axis_poll();
    }
}

/* the motion step "runs" for motion_cost ticks: the timer interrupts preempt it */
void fw_host_busy(void) {
    uint32_t i;
    for (i = 0; i < sim.motion_cost; i++) {
        sim.now++;
        isr();
        axes_background();
    }
}

/* the main loops spin until the next tick; a motion step that outlasts the tick (the
 * simulated timer advanced inside it) hands back to the timer */
static void background_until_idle(void) {
    uint32_t t0 = sim.now;
    do {
        fw_background();
        axes_background();
    } while ((sim.now == t0) && ((fw.release != fw.done) || (hal_host.rxr.head != hal_host.rxr.tail) ||
                                 (hal_host.alr.head != hal_host.alr.tail)));
}

static void do_reset(void) {
    hal_host_reset();
    (void)memset(&sim, 0, sizeof(sim));
    hal_init();
    fw_init();
    for (uint8_t k = 0; k < 2u; k++) {
        ax_select(k);
        hal_ax_init();
        fw_axis_init();
    }
}

/* wheel k's sensors; a reversed axis sees its motor's values, which are the negated ones */
static void do_set_sensors(const uint16_t qei[2], const uint16_t adc[2]) {
    for (uint8_t k = 0; k < 2u; k++) {
        if ((hal_ax_host[k].id & HAL_AX_ID_REVERSE) != 0u) {
            hal_ax_host[k].qei = (uint16_t)(0u - qei[k]);
            hal_ax_host[k].adc = (uint16_t)((2u * (uint16_t)FW_ADC_ZERO) - adc[k]);
        } else {
            hal_ax_host[k].qei = qei[k];
            hal_ax_host[k].adc = adc[k];
        }
    }
}

/* the wheels' duty (+ = forward); the bridges' enable: 1 only if both are on */
static uint8_t do_get_pwm(int16_t duty_q15[2]) {
    for (uint8_t k = 0; k < 2u; k++) {
        int16_t d = hal_ax_host[k].pwm;
        if ((hal_ax_host[k].id & HAL_AX_ID_REVERSE) == 0u) {
            duty_q15[k] = d;
        } else if (d == INT16_MIN) {
            duty_q15[k] = INT16_MAX;
        } else {
            duty_q15[k] = (int16_t)-d;
        }
    }
    return both_enabled();
}

static void do_tick(void) {
    sim.now++;
    isr();
    background_until_idle();
}

/* ---- the API on an instance (wmr_fwi_*) ---- */

uint32_t wmr_fw_size(void) { return (uint32_t)sizeof(wmr_fw_t); }
wmr_fw_t *wmr_fw_init(void *mem) {
    wmr_fw_t *w = (wmr_fw_t *)mem;
    (void)memset(w, 0, sizeof(*w));
    wmr_fwi_reset(w);
    return w;
}
void wmr_fw_release(wmr_fw_t *w) {
    if (cur == w) {
        cur = NULL; /* this thread's pointers are set again at the next entry */
    }
}

void wmr_fwi_reset(wmr_fw_t *w) {
    enter(w);
    do_reset();
}
void wmr_fwi_set_sensors(wmr_fw_t *w, const uint16_t qei[2], const uint16_t adc[2]) {
    enter(w);
    do_set_sensors(qei, adc);
}
uint8_t wmr_fwi_get_pwm(wmr_fw_t *w, int16_t duty_q15[2]) {
    enter(w);
    return do_get_pwm(duty_q15);
}
void wmr_fwi_axis_cut(wmr_fw_t *w, uint8_t axis, uint8_t cut) {
    enter(w);
    hal_ax_host[axis & 1u].cut = cut;
}
void wmr_fwi_axis_set_id(wmr_fw_t *w, uint8_t axis, uint8_t id) {
    enter(w);
    hal_ax_host[axis & 1u].id = id;
    ax_select(axis & 1u);
    fw_axis_init();
}
void wmr_fwi_tick(wmr_fw_t *w) {
    enter(w);
    do_tick();
}
void wmr_fwi_run(wmr_fw_t *w, uint32_t ticks) {
    uint32_t end;
    enter(w);
    end = sim.now + ticks;
    while (((end - sim.now) - 1u) < 0x7FFFFFFFu) { /* end after now: (int32_t)(end - now) > 0 */
        do_tick();
    }
}
uint8_t wmr_fwi_tick_io(wmr_fw_t *w, const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]) {
    enter(w);
    do_set_sensors(qei, adc);
    do_tick();
    return do_get_pwm(duty_q15);
}

void wmr_fwi_motion_step_io(wmr_fw_t *w, const uint16_t qei[2], int32_t i_ref_q16[2]) {
    enter(w);
    fw.enc_snap[0] = qei[0];
    fw.enc_snap[1] = qei[1];
    fw.al_fresh[0] = 1u; /* as if both axes had answered */
    fw.al_fresh[1] = 1u;
    fw.release++;
    hal_host.bus_off = 1;
    fw_motion_step();
    hal_host.bus_off = 0;
    i_ref_q16[0] = FW_REQ_EXT(fw.io.i_ref[0], WMR_CURRENT_LOOP_I_REF_FRAC_0);
    i_ref_q16[1] = FW_REQ_EXT(fw.io.i_ref[1], WMR_CURRENT_LOOP_I_REF_FRAC_1);
}

uint32_t wmr_fwi_rx(wmr_fw_t *w, const uint8_t *p, uint32_t n) {
    uint32_t i;
    enter(w);
    for (i = 0; i < n; i++) {
        if (fw_ring_put(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, p[i]) == 0u) {
            fw_link_poll(255u); /* the background keeps up with the line */
            (void)fw_ring_put(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, p[i]);
        }
    }
    while (hal_host.rxr.head != hal_host.rxr.tail) {
        fw_link_poll(255u);
    }
    return n;
}

uint32_t wmr_fwi_tx(wmr_fw_t *w, uint8_t *out, uint32_t max) {
    uint32_t n;
    enter(w);
    n = (hal_host.tx_n < max) ? hal_host.tx_n : max;
    (void)memcpy(out, hal_host.tx, n);
    (void)memmove(hal_host.tx, &hal_host.tx[n], hal_host.tx_n - n);
    hal_host.tx_n -= n;
    return n;
}

void wmr_fwi_status(wmr_fw_t *w, fw_status_t *s) {
    fw_tx_t keep;
    enter(w);
    keep = fw_tx; /* fw_status builds the STATUS payload in the send buffer */
    fw_status();
    *s = fw_tx.s.status;
    fw_tx = keep;
}
void wmr_fwi_link_idle(wmr_fw_t *w) {
    enter(w);
    fw_link_idle();
}

void wmr_fwi_peek(wmr_fw_t *w, wmr_fw_peek_t *p) {
    enter(w);
    (void)memset(p, 0, sizeof(*p));
    p->tick = fw.tick;
    p->now = sim.now;
    p->mode = fw.mode;
    p->motors_on = fw.motors_on;
    p->timed_out = fw.timed_out;
    p->pwm_enable = both_enabled();
    p->q[0] = FW_REQ_EXT(fw.q[0], WMR_ODOMETRY_Q_FRAC_0);
    p->q[1] = FW_REQ_EXT(fw.q[1], WMR_ODOMETRY_Q_FRAC_1);
    p->q[2] = FW_REQ_EXT(fw.q[2], WMR_ODOMETRY_Q_FRAC_2);
    p->eta[0] = fw.eta_q16[0];
    p->eta[1] = fw.eta_q16[1];
    p->i_meas[0] = FW_REQ_EXT(fw.io.i_meas[0], WMR_CURRENT_LOOP_I_MEAS_FRAC_0);
    p->i_meas[1] = FW_REQ_EXT(fw.io.i_meas[1], WMR_CURRENT_LOOP_I_MEAS_FRAC_1);
    p->i_ref[0] = FW_REQ_EXT(fw.io.i_ref[0], WMR_CURRENT_LOOP_I_REF_FRAC_0);
    p->i_ref[1] = FW_REQ_EXT(fw.io.i_ref[1], WMR_CURRENT_LOOP_I_REF_FRAC_1);
    p->duty[0] = fw.io.duty[0];
    p->duty[1] = fw.io.duty[1];
    p->link_age = fw.link_age;
    p->tau[0] = FW_REQ_EXT(fw_law.tau_c[0], WMR_TORQUE_TO_CURRENT_TAU_FRAC_0);
    p->tau[1] = FW_REQ_EXT(fw_law.tau_c[1], WMR_TORQUE_TO_CURRENT_TAU_FRAC_1);
    for (uint8_t k = 0; k < 2u; k++) {
        p->axis_on[k] = ax_inst[k].on;
        p->axis_duty[k] = ax_inst[k].duty;
        p->axis_link_bad[k] = (uint16_t)(ax_inst[k].rx.bad + ax_inst[k].missed);
        p->axis_integ[k] = ax_inst[k].integ;
    }
}

uint32_t wmr_fwi_msgs_handled(wmr_fw_t *w) { return w->s.sm.msgs; }
void wmr_fwi_set_msg_hook(wmr_fw_t *w, void (*hook)(const fw_msg_t *m)) { w->msg_hook = hook; }
void wmr_fwi_sim_set_motion_cost(wmr_fw_t *w, uint32_t ticks) { w->s.sm.motion_cost = ticks; }
void wmr_fwi_trace_enable(wmr_fw_t *w, uint8_t on) {
    w->s.sm.trace_on = on;
    w->s.sm.trace_n = 0;
}
uint32_t wmr_fwi_trace(wmr_fw_t *w, uint32_t *ticks, uint8_t *events, uint32_t max) {
    uint32_t n = (w->s.sm.trace_n < max) ? w->s.sm.trace_n : max;
    (void)memcpy(ticks, w->trace_tick, n * sizeof(*ticks));
    (void)memcpy(events, w->trace_ev, n);
    return n;
}

/* everything the firmware keeps between calls is the instance's s (the statics of fw_app.c
 * and fw_axis.c are scratch, written before they are read, and per thread) */
uint32_t wmr_fw_state_size(void) { return (uint32_t)sizeof(wmr_fw_state_t); }
void wmr_fwi_state_save(wmr_fw_t *w, void *buf) { (void)memcpy(buf, &w->s, sizeof(w->s)); }
void wmr_fwi_state_load(wmr_fw_t *w, const void *buf) { (void)memcpy(&w->s, buf, sizeof(w->s)); }

/* the protocol alone, on the instance's parser: its state is set aside meanwhile */
uint32_t wmr_fwi_proto_roundtrip(wmr_fw_t *w, const uint8_t *frame, uint32_t n, uint8_t dir, uint8_t *out) {
    fw_parser_t rx;
    fw_counter_t cnt[FW_N_COUNTERS];
    fw_msg_t m;
    uint32_t i;
    uint8_t got = 0u;
    uint32_t len = 0u;
    enter(w);
    rx = fw_rx;
    (void)memcpy(cnt, fw_cnt, sizeof(cnt));
    fw_parser_init(dir);
    for (i = 0; i < n; i++) {
        fw_parser_push(frame[i]);
        if (fw_parser_poll(0u) != 0u) {
            got = 1u;
            break;
        }
    }
    if ((got != 0u) && (fw_msg_decode(&m) == 0u)) {
        len = fw_msg_encode(&m, out);
    }
    fw_rx = rx;
    (void)memcpy(fw_cnt, cnt, sizeof(cnt));
    return len;
}

/* ---- the single-instance API: one default instance per process ---- */

static wmr_fw_t *dflt(void) {
    static wmr_fw_t d;
    static uint8_t ready;
    if (!ready) {
        ready = 1;
        wmr_fwi_reset(&d);
    }
    return &d;
}
wmr_fw_t *wmr_fw_default(void) { return dflt(); }
void wmr_fw_reset(void) { wmr_fwi_reset(dflt()); }
void wmr_fw_set_sensors(const uint16_t qei[2], const uint16_t adc[2]) { wmr_fwi_set_sensors(dflt(), qei, adc); }
uint8_t wmr_fw_get_pwm(int16_t duty_q15[2]) { return wmr_fwi_get_pwm(dflt(), duty_q15); }
void wmr_fw_axis_cut(uint8_t axis, uint8_t cut) { wmr_fwi_axis_cut(dflt(), axis, cut); }
void wmr_fw_axis_set_id(uint8_t axis, uint8_t id) { wmr_fwi_axis_set_id(dflt(), axis, id); }
void wmr_fw_tick(void) { wmr_fwi_tick(dflt()); }
void wmr_fw_run(uint32_t ticks) { wmr_fwi_run(dflt(), ticks); }
uint8_t wmr_fw_tick_io(const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]) {
    return wmr_fwi_tick_io(dflt(), qei, adc, duty_q15);
}
void wmr_fw_motion_step_io(const uint16_t qei[2], int32_t i_ref_q16[2]) { wmr_fwi_motion_step_io(dflt(), qei, i_ref_q16); }
uint32_t wmr_fw_rx(const uint8_t *p, uint32_t n) { return wmr_fwi_rx(dflt(), p, n); }
uint32_t wmr_fw_tx(uint8_t *out, uint32_t max) { return wmr_fwi_tx(dflt(), out, max); }
void wmr_fw_link_idle(void) { wmr_fwi_link_idle(dflt()); }
void wmr_fw_status(fw_status_t *s) { wmr_fwi_status(dflt(), s); }
void wmr_fw_peek(wmr_fw_peek_t *p) { wmr_fwi_peek(dflt(), p); }
uint32_t wmr_fw_msgs_handled(void) { return wmr_fwi_msgs_handled(dflt()); }
void wmr_fw_set_msg_hook(void (*hook)(const fw_msg_t *m)) { wmr_fwi_set_msg_hook(dflt(), hook); }
void wmr_fw_sim_set_motion_cost(uint32_t ticks) { wmr_fwi_sim_set_motion_cost(dflt(), ticks); }
void wmr_fw_trace_enable(uint8_t on) { wmr_fwi_trace_enable(dflt(), on); }
uint32_t wmr_fw_trace(uint32_t *ticks, uint8_t *events, uint32_t max) { return wmr_fwi_trace(dflt(), ticks, events, max); }
uint32_t wmr_fw_proto_roundtrip(const uint8_t *frame, uint32_t n, uint8_t dir, uint8_t *out) {
    return wmr_fwi_proto_roundtrip(dflt(), frame, n, dir, out);
}
void wmr_fw_state_save(void *buf) { wmr_fwi_state_save(dflt(), buf); }
void wmr_fw_state_load(const void *buf) { wmr_fwi_state_load(dflt(), buf); }
