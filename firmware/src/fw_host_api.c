/* fw_host_api.c: simulated timer and the host API of fw_host_api.h: one motion controller
 * and two axis controllers (their application code unchanged) joined by the axis link's
 * real frames. Time advances in current-loop ticks. */
#include <assert.h>
#include <string.h>
#include "fw_app.h"
#include "fw_axis.h"
#include "fw_host_api.h"
#include "hal.h"
#include "hal_axis.h"
#include "hal_host.h"
#include "fw_fixed.h"

static fw_axis_t ax_inst[2];
fw_axis_t *fw_ax_cur = &ax_inst[0];

static void ax_select(uint8_t k) {
    fw_ax_cur = &ax_inst[k];
    hal_ax_cur = &hal_ax_host[k];
}

#define FW_REQ_EXT(v, F) FW_REQ((v), (F), FW_WIRE_FRAC) /* to Q16 */

typedef struct {
    uint32_t now, motion_cost, msgs, trace_n;
    uint8_t trace_on, div;
} sim_t;

static sim_t sim;
static uint32_t trace_tick[HAL_HOST_TRACE_MAX];
static uint8_t trace_ev[HAL_HOST_TRACE_MAX];
static void (*msg_hook)(const fw_msg_t *m);

void fw_host_trace(uint8_t ev) {
    if (sim.trace_on && sim.trace_n < HAL_HOST_TRACE_MAX) {
        trace_tick[sim.trace_n] = sim.now;
        trace_ev[sim.trace_n] = ev;
        sim.trace_n++;
    }
}

void fw_host_on_msg(const fw_msg_t *m) {
    sim.msgs++;
    if (msg_hook) msg_hook(m);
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
    } while (sim.now == t0 && (fw.release != fw.done || hal_host.rxr.head != hal_host.rxr.tail ||
                               hal_host.alr.head != hal_host.alr.tail));
}

void wmr_fw_reset(void) {
    hal_host_reset();
    memset(&sim, 0, sizeof(sim));
    hal_init();
    fw_init();
    for (uint8_t k = 0; k < 2u; k++) {
        ax_select(k);
        hal_ax_init();
        fw_axis_init();
    }
}

/* wheel k's sensors; a reversed axis sees its motor's values, which are the negated ones */
void wmr_fw_set_sensors(const uint16_t qei[2], const uint16_t adc[2]) {
    for (uint8_t k = 0; k < 2u; k++) {
        uint8_t rev = (hal_ax_host[k].id & HAL_AX_ID_REVERSE) != 0u;
        hal_ax_host[k].qei = rev ? (uint16_t)(0u - qei[k]) : qei[k];
        hal_ax_host[k].adc = rev ? (uint16_t)(2 * FW_ADC_ZERO - adc[k]) : adc[k];
    }
}

/* the wheels' duty (+ = forward); the bridges' enable: 1 only if both are on */
uint8_t wmr_fw_get_pwm(int16_t duty_q15[2]) {
    for (uint8_t k = 0; k < 2u; k++) {
        int16_t d = hal_ax_host[k].pwm;
        duty_q15[k] = (hal_ax_host[k].id & HAL_AX_ID_REVERSE) ? (int16_t)(d == INT16_MIN ? INT16_MAX : -d) : d;
    }
    return (uint8_t)(hal_ax_host[0].pwm_enable && hal_ax_host[1].pwm_enable);
}

void wmr_fw_axis_cut(uint8_t axis, uint8_t cut) { hal_ax_host[axis & 1u].cut = cut; }
void wmr_fw_axis_set_id(uint8_t axis, uint8_t id) {
    hal_ax_host[axis & 1u].id = id;
    ax_select(axis & 1u);
    fw_axis_init();
}

void wmr_fw_tick(void) {
    sim.now++;
    isr();
    background_until_idle();
}

void wmr_fw_run(uint32_t ticks) {
    uint32_t end = sim.now + ticks;
    while ((int32_t)(end - sim.now) > 0) wmr_fw_tick();
}

uint8_t wmr_fw_tick_io(const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]) {
    wmr_fw_set_sensors(qei, adc);
    wmr_fw_tick();
    return wmr_fw_get_pwm(duty_q15);
}

void wmr_fw_motion_step_io(const uint16_t qei[2], int32_t i_ref_q16[2]) {
    fw.enc_snap[0] = qei[0];
    fw.enc_snap[1] = qei[1];
    fw.al_fresh[0] = fw.al_fresh[1] = 1; /* as if both axes had answered */
    fw.release++;
    hal_host.bus_off = 1;
    fw_motion_step();
    hal_host.bus_off = 0;
    i_ref_q16[0] = FW_REQ_EXT(fw.io.i_ref[0], WMR_CURRENT_LOOP_I_REF_FRAC_0);
    i_ref_q16[1] = FW_REQ_EXT(fw.io.i_ref[1], WMR_CURRENT_LOOP_I_REF_FRAC_1);
}

uint32_t wmr_fw_rx(const uint8_t *p, uint32_t n) {
    uint32_t i;
    for (i = 0; i < n; i++) {
        if (!fw_ring_put(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, p[i])) {
            fw_link_poll(255); /* the background keeps up with the line */
            fw_ring_put(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, p[i]);
        }
    }
    while (hal_host.rxr.head != hal_host.rxr.tail) fw_link_poll(255);
    return n;
}

uint32_t wmr_fw_tx(uint8_t *out, uint32_t max) {
    uint32_t n = hal_host.tx_n < max ? hal_host.tx_n : max;
    memcpy(out, hal_host.tx, n);
    memmove(hal_host.tx, hal_host.tx + n, hal_host.tx_n - n);
    hal_host.tx_n -= n;
    return n;
}

void wmr_fw_status(fw_status_t *s) {
    fw_tx_t keep = fw_tx; /* fw_status builds the STATUS payload in the send buffer */
    fw_status();
    *s = fw_tx.s.status;
    fw_tx = keep;
}
void wmr_fw_link_idle(void) { fw_link_idle(); }

void wmr_fw_peek(wmr_fw_peek_t *p) {
    memset(p, 0, sizeof(*p));
    p->tick = fw.tick;
    p->now = sim.now;
    p->mode = fw.mode;
    p->motors_on = fw.motors_on;
    p->timed_out = fw.timed_out;
    p->pwm_enable = (uint8_t)(hal_ax_host[0].pwm_enable && hal_ax_host[1].pwm_enable);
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
    }
}

uint32_t wmr_fw_msgs_handled(void) { return sim.msgs; }
void wmr_fw_set_msg_hook(void (*hook)(const fw_msg_t *m)) { msg_hook = hook; }
void wmr_fw_sim_set_motion_cost(uint32_t ticks) { sim.motion_cost = ticks; }
void wmr_fw_trace_enable(uint8_t on) {
    sim.trace_on = on;
    sim.trace_n = 0;
}
uint32_t wmr_fw_trace(uint32_t *ticks, uint8_t *events, uint32_t max) {
    uint32_t n = sim.trace_n < max ? sim.trace_n : max;
    memcpy(ticks, trace_tick, n * sizeof(*ticks));
    memcpy(events, trace_ev, n);
    return n;
}

/* everything the firmware keeps between calls (the statics of fw_app.c and hal_host.c
 * that are not listed are scratch, written before they are read) */
#define STATE_PARTS(X) X(fw) X(fw_law) X(fw_link) X(fw_rx) X(fw_tx) X(fw_cnt) X(hal_host) X(sim) \
    X(ax_inst) X(hal_ax_host)
#define PART_SIZE(v) + sizeof(v)
#define PART_SAVE(v) memcpy(b, &v, sizeof(v)); b += sizeof(v);
#define PART_LOAD(v) memcpy(&v, b, sizeof(v)); b += sizeof(v);

uint32_t wmr_fw_state_size(void) { return (uint32_t)(0 STATE_PARTS(PART_SIZE)); }
void wmr_fw_state_save(void *buf) {
    uint8_t *b = buf;
    STATE_PARTS(PART_SAVE)
}
void wmr_fw_state_load(const void *buf) {
    const uint8_t *b = buf;
    STATE_PARTS(PART_LOAD)
}

/* the protocol alone, on the firmware's one parser: its state is set aside meanwhile */
uint32_t wmr_fw_proto_roundtrip(const uint8_t *frame, uint32_t n, uint8_t dir, uint8_t *out) {
    fw_parser_t rx = fw_rx;
    fw_counter_t cnt[FW_N_COUNTERS];
    fw_msg_t m;
    uint32_t i, got = 0, len = 0;
    memcpy(cnt, fw_cnt, sizeof(cnt));
    fw_parser_init(dir);
    for (i = 0; i < n; i++) {
        fw_parser_push(frame[i]);
        if (fw_parser_poll(0)) {
            got = 1;
            break;
        }
    }
    if (got && !fw_msg_decode(&m)) len = fw_msg_encode(&m, out);
    fw_rx = rx;
    memcpy(fw_cnt, cnt, sizeof(cnt));
    return len;
}
