/* pil_gpsim_module.cc: a gpsim module that puts the PIL loop's plant side inside gpsim, so
 * that the simulation runs between the PC's stops without one stop per motion period
 * (pyruntime/pil/modloop.py, docs/pil-loop.md "The plant side in gpsim").
 *
 * It is the same plant side as the lock-step loop (pyruntime/pil/loop.py), tick for tick:
 * the two host axis controllers (libpilax: pil_axes.c, fw_axis.c, fw_alink.c, hal_host.c,
 * unchanged application code) and the motor plant (libpilplant: CasADi's C of
 * motor_substep), both loaded with dlopen from the paths the runner gives. At each current
 * tick's first cycle t0 + j pc it ends tick j - 1 (the axes' background on the axis-link
 * bytes whose stop bit fell in it, then one plant step with its duty) and starts tick j
 * (sensors of the state, the axes' tick interrupt, their reply bytes onto the line now).
 *
 * Its pins are UART lines, 8N1, written here rather than reusing gpsim's usart module,
 * because that module hands received bytes only to its console, not to other code:
 *   RX  <- the image's axis-link TX pin: the image's requests;
 *   TX  -> the image's axis-link RX pin: the axes' replies;
 *   PCTX -> the image's PC-link RX pin: the PC's bytes (queued by the runner, each from its
 *           cycle on).
 * It also taps two of the image's registers (TXREG1: the PC's bytes; ms_rel: the motion step's
 * start and end). Configuration and results go through one shared-memory file (pil_shm.h) named by the
 * environment variable WMR_PIL_SHM; `NAME.start = 1` starts the ticks, `NAME.kick = 1`
 * tells the module that the runner queued PC bytes. */
#define IN_MODULE

#include <dlfcn.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <gpsim/breakpoints.h>
#include <gpsim/gpsim_time.h>
#include <gpsim/modules.h>
#include <gpsim/processor.h>
#include <gpsim/registers.h>
#include <gpsim/stimuli.h>
#include <gpsim/trigger.h>
#include <gpsim/value.h>

extern "C" {
#include "pil_shm.h"
}

namespace {

typedef void *(*ax_new_t)(void);
typedef uint8_t (*ax_isr_t)(void *, const uint16_t *, const uint16_t *, int16_t *);
typedef void (*ax_poll_t)(void *, const uint8_t *, uint32_t);
typedef uint32_t (*ax_tx_t)(void *, uint8_t *, uint32_t);
typedef void (*ax_cut_t)(void *, uint8_t, uint8_t);
typedef void (*ax_peek_t)(const void *, uint8_t *, int16_t *, int32_t *, uint16_t *);
typedef int (*plant_t)(const double **, double **, long long *, double *, int);

class PilAxes;

/* One UART transmitter on an output pin: bytes from a FIFO, each from its own cycle on.
 * Its timing is that of gpsim's usart module, which the lock-step loop sends with, so that
 * the two loops can be compared bit for bit: a byte's start bit begins one bit time after
 * the byte is taken, and a byte takes 11 bit times (two stop bits). The pin is set only
 * where the level changes, one cycle break per run of equal bits: the same waveform as a
 * break per bit, at about half the breaks. */
class UartTx : public TriggerObject {
public:
    IO_bi_directional *pin = nullptr;
    int64_t bit = 16;
    uint8_t fifo[1024];
    int64_t when[1024];
    unsigned head = 0, tail = 0;
    bool busy = false;
    bool level = true;        /* the line idles high */
    uint32_t sr = 0;          /* the frame's 11 bits, LSB first */
    int idx = 0;              /* the next bit to put (11: the frame's end; -1: waiting) */
    uint64_t *log_n = nullptr;   /* if set: the cycle each byte is taken, into log_cycle */
    int64_t *log_cycle = nullptr;

    void push(uint8_t b, int64_t at) {
        if (((tail + 1u) & 1023u) == head) return;   /* full: cannot happen at these rates */
        fifo[tail] = b;
        when[tail] = at;
        tail = (tail + 1u) & 1023u;
    }
    /* take the next byte now, or at its cycle, if the line is idle */
    void kick() {
        if (busy || head == tail) return;
        int64_t now = (int64_t)get_cycles().get();
        busy = true;
        if (when[head] > now) {
            idx = -1;                                /* waiting for the byte's cycle */
            get_cycles().set_break((guint64)when[head], this);
        } else {
            take();
        }
    }
    void take() {
        /* start 0, 8 data bits LSB first, two stop bits 1 */
        sr = ((uint32_t)fifo[head] << 1) | (3u << 9);
        head = (head + 1u) & 1023u;
        idx = 0;
        if (log_n) {
            log_cycle[*log_n % PIL_BYTES] = (int64_t)get_cycles().get();
            (*log_n)++;
        }
        get_cycles().set_break(get_cycles().get() + (guint64)bit, this);
    }
    void callback() override {
        if (idx < 0) { take(); return; }
        if (idx <= 10) {              /* bit idx is due now: put it, skip the run of its level */
            bool b = ((sr >> idx) & 1u) != 0u;
            if (b != level) {
                pin->putState(b);
                level = b;
            }
            int r = 1;
            while (idx + r <= 10 && (((sr >> (idx + r)) & 1u) != 0u) == b) r++;
            idx += r;
            if (idx <= 10) {
                get_cycles().set_break(get_cycles().get() + (guint64)(r * bit), this);
                return;
            }
            if (r > 1) {              /* the run ends the frame: its end at the last bit's time */
                get_cycles().set_break(get_cycles().get() + (guint64)((r - 1) * bit), this);
                return;
            }
        }
        busy = false;                 /* at the second stop bit's start, as the usart module */
        if (head != tail && when[head] <= (int64_t)get_cycles().get()) {
            busy = true;
            take();
        } else {
            kick();
        }
    }
};

/* One UART receiver on an input pin, from its edges: a falling edge on the idle line starts
 * a byte; at the middle of its stop bit the byte is read from the edges seen since. */
class UartRx : public TriggerObject {
public:
    PilAxes *owner = nullptr;
    int64_t bit = 16;
    bool level = true, busy = false;
    int64_t start = 0;
    int64_t edge_c[16];
    bool edge_v[16];
    int n_edges = 0;

    void edge(bool v) {
        int64_t now = (int64_t)get_cycles().get();
        level = v;
        if (!busy) {
            if (!v) {
                busy = true;
                start = now;
                n_edges = 0;
                get_cycles().set_break((guint64)(now + bit * 9 + bit / 2), this);
            }
            return;
        }
        if (n_edges < 16) {
            edge_c[n_edges] = now;
            edge_v[n_edges] = v;
            n_edges++;
        }
    }
    bool at(int64_t c) const {
        bool v = false;                               /* the start bit's level */
        for (int i = 0; i < n_edges && edge_c[i] <= c; i++) v = edge_v[i];
        return v;
    }
    void callback() override;
};

class RxPin : public IO_bi_directional_pu {
public:
    UartRx *rx;
    RxPin(UartRx *r, const char *name) : IO_bi_directional_pu(name), rx(r) {
        bDrivenState = true;
        update_direction(0, true);
        bPullUp = true;
        Zpullup = 10e3;
    }
    void setDrivenState(bool v) override {
        if (v != bDrivenState) {
            bDrivenState = v;
            IOPIN::setDrivenState(v);
            rx->edge(v);
        }
    }
};

class TxPin : public IO_bi_directional {
public:
    explicit TxPin(const char *name) : IO_bi_directional(name) {
        bDrivingState = true;
        update_direction(1, true);
    }
};

/* A tap on one of the image's registers: records each write (and, if asked, each read)
 * with its cycle, and passes the access on. gpsim's own `log` does the same at about 50 us
 * an access (it saves the whole processor's state into its trace each time: measured with
 * perf), which cost more than the simulation itself. */
class Tap : public BreakpointRegister {
public:
    uint64_t *n;
    int64_t *cycles;
    uint8_t *bytes;           /* the written values (writes only) or nullptr */
    int64_t (*kinds)[2];      /* (cycle, write) of every access, or nullptr */
    Tap(Processor *cpu, unsigned addr, uint64_t *n_, int64_t *cyc, uint8_t *b, int64_t (*k)[2])
        : BreakpointRegister(cpu, nullptr, cpu->rma.get_register(addr)), n(n_), cycles(cyc), bytes(b), kinds(k) {
        address = addr;
    }
    void note(bool write, unsigned v) {
        uint64_t i = *n;
        int64_t c = (int64_t)get_cycles().get();
        if (kinds) {
            kinds[i % PIL_BYTES][0] = c;
            kinds[i % PIL_BYTES][1] = write ? 1 : 0;
        } else {
            cycles[i % PIL_BYTES] = c;
            bytes[i % PIL_BYTES] = (uint8_t)v;
        }
        *n = i + 1;
    }
    void put(unsigned int v) override { getReplaced()->put(v); note(true, v); }
    void putRV(RegisterValue rv) override { getReplaced()->putRV(rv); note(true, rv.data); }
    void setbit(unsigned int b, bool v) override {
        getReplaced()->setbit(b, v);
        note(true, getReplaced()->get_value());
    }
    unsigned int get() override {
        if (kinds) note(false, 0);
        return getReplaced()->get();
    }
    RegisterValue getRV() override {
        if (kinds) note(false, 0);
        return getReplaced()->getRV();
    }
    bool get_bit(unsigned int b) override {
        if (kinds) note(false, 0);
        return getReplaced()->get_bit(b);
    }
};

class PilAxes;

class Command : public Integer {
public:
    PilAxes *m;
    int what;
    Command(PilAxes *mod, const char *name, int w, const char *desc) : Integer(name, 0, desc), m(mod), what(w) {}
    void set(gint64 v) override;
    void set(int v) override { set((gint64)v); }
    void set(Value *v) override {
        gint64 i = 0;
        v->get(i);
        set(i);
    }
};

class PilAxes : public Module, public TriggerObject {
public:
    pil_shm_t *shm = nullptr;
    UartRx rx;
    UartTx tx, pctx;
    RxPin *rxpin = nullptr;
    TxPin *txpin = nullptr, *pctxpin = nullptr;
    Command *c_start = nullptr, *c_kick = nullptr;
    void *ax = nullptr;
    ax_isr_t ax_isr = nullptr;
    ax_poll_t ax_poll = nullptr;
    ax_tx_t ax_tx = nullptr;
    ax_cut_t ax_cut = nullptr;
    ax_peek_t ax_peek = nullptr;
    plant_t plant = nullptr;
    int64_t j = 0;                       /* the tick that runs now */
    bool running = false, cut = false;
    int16_t duty[2] = {0, 0};
    uint8_t rxbuf[256];
    uint32_t rxn = 0;                    /* this tick's axis-link bytes */
    int on[2] = {-1, -1};
    uint64_t pcq_taken = 0;              /* PC bytes moved from the shared queue to pctx */
    double y[PIL_NX_MAX], v[2];
    long long iw[256];
    double w[4096];

    explicit PilAxes(const char *name) : Module(name, "PIL axes and motor plant") {
        rx.owner = this;
        create_pkg(3);
        rxpin = new RxPin(&rx, "RX");
        txpin = new TxPin("TX");
        pctxpin = new TxPin("PCTX");
        tx.pin = txpin;
        pctx.pin = pctxpin;
        addSymbol(rxpin);
        addSymbol(txpin);
        addSymbol(pctxpin);
        assign_pin(1, rxpin);
        assign_pin(2, txpin);
        assign_pin(3, pctxpin);
        c_start = new Command(this, "start", 0, "1: map the shared memory and start the ticks");
        c_kick = new Command(this, "kick", 1, "1: the runner queued PC bytes");
        addSymbol(c_start);
        addSymbol(c_kick);
    }

    void fail(const char *what, const char *detail) {
        if (shm) snprintf(shm->error, sizeof shm->error, "%s%s%s", what, detail ? ": " : "", detail ? detail : "");
        fprintf(stderr, "pil module: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
        running = false;
    }

    void start() {
        const char *path = getenv("WMR_PIL_SHM");
        int fd = path ? open(path, O_RDWR) : -1;
        if (fd < 0) { fprintf(stderr, "pil module: WMR_PIL_SHM not set or not readable\n"); return; }
        struct stat st;
        if (fstat(fd, &st) != 0 || (size_t)st.st_size != sizeof(pil_shm_t)) {
            /* another layout: mapping it whole would fault past the file's end */
            fprintf(stderr, "pil module: the shared memory is %lld B, pil_shm.h's layout %zu B\n",
                    (long long)st.st_size, sizeof(pil_shm_t));
            close(fd);
            return;
        }
        void *p = mmap(nullptr, sizeof(pil_shm_t), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        close(fd);
        if (p == MAP_FAILED) { fprintf(stderr, "pil module: cannot map %s\n", path); return; }
        shm = (pil_shm_t *)p;
        if (shm->magic != PIL_SHM_MAGIC || shm->size != sizeof(pil_shm_t) || shm->nx > PIL_NX_MAX ||
            shm->nv != 2) {
            fail("shared memory layout differs from pil_shm.h", nullptr);
            return;
        }
        void *la = dlopen(shm->axes_so, RTLD_NOW | RTLD_LOCAL);
        void *lp = dlopen(shm->plant_so, RTLD_NOW | RTLD_LOCAL);
        if (!la || !lp) { fail("dlopen", dlerror()); return; }
        ax_new_t ax_new = (ax_new_t)dlsym(la, "pil_ax_new");
        ax_isr = (ax_isr_t)dlsym(la, "pil_ax_isr");
        ax_poll = (ax_poll_t)dlsym(la, "pil_ax_poll");
        ax_tx = (ax_tx_t)dlsym(la, "pil_ax_tx");
        ax_cut = (ax_cut_t)dlsym(la, "pil_ax_cut");
        ax_peek = (ax_peek_t)dlsym(la, "pil_ax_peek");
        plant = (plant_t)dlsym(lp, "pil_plant");
        if (!ax_new || !ax_isr || !ax_poll || !ax_tx || !ax_cut || !ax_peek || !plant) {
            fail("a symbol is missing", dlerror());
            return;
        }
        ax = ax_new();
        if (!ax) { fail("pil_ax_new failed", nullptr); return; }
        Processor *cpu = get_active_cpu();
        if ((shm->tap_tx >= 0 || shm->tap_step >= 0) && !cpu) { fail("no processor", nullptr); return; }
        if (shm->tap_tx >= 0)
            cpu->rma.insertRegister((unsigned)shm->tap_tx, new Tap(cpu, (unsigned)shm->tap_tx, &shm->pcb_n,
                                                                  shm->pcb_cycle, shm->pcb_byte, nullptr));
        if (shm->tap_step >= 0)
            cpu->rma.insertRegister((unsigned)shm->tap_step, new Tap(cpu, (unsigned)shm->tap_step, &shm->st_n,
                                                                    nullptr, nullptr, shm->st));
        memcpy(shm->xp, shm->xp0, sizeof shm->xp);
        rx.bit = shm->ax_bit;
        tx.bit = shm->ax_bit;
        pctx.bit = shm->pc_bit;
        pctx.log_n = &shm->pct_n;
        pctx.log_cycle = shm->pct_cycle;
        j = 0;
        running = true;
        get_cycles().set_break((guint64)shm->t0, this);
    }

    void kick() {
        if (!shm) return;
        for (; pcq_taken < shm->pcq_n; pcq_taken++)
            pctx.push(shm->pcq_byte[pcq_taken % PIL_BYTES], shm->pcq_cycle[pcq_taken % PIL_BYTES]);
        pctx.kick();
    }

    void rx_byte(uint8_t b) {
        if (!running) return;
        int64_t k = ((int64_t)get_cycles().get() - shm->t0) / shm->pc;
        uint64_t n = shm->rx_n;
        shm->rx_tick[n % PIL_BYTES] = k;
        shm->rx_byte[n % PIL_BYTES] = b;
        shm->rx_n = n + 1;
        if (rxn < sizeof rxbuf) rxbuf[rxn++] = b;
    }

    /* the sensors of the state (pyruntime/pil/loop.py Loop._sensors), the same doubles */
    void sensors(uint16_t qei[2], uint16_t adc[2]) {
        for (int k = 0; k < 2; k++) {
            double c = std::floor(shm->xp[shm->th0 + k] * shm->counts_per_rad);
            qei[k] = (uint16_t)((int64_t)c & 0xFFFF);
            double a = std::floor(shm->xp[shm->i0 + k] * shm->adc_k + shm->adc_zero + 0.5);
            int64_t ai = (int64_t)a;
            adc[k] = (uint16_t)(ai < 0 ? 0 : (ai > shm->adc_max ? shm->adc_max : ai));
        }
    }

    void end_tick() {   /* tick j - 1: the axes' background on its bytes, one plant step */
        int64_t jp = j - 1;
        bool c = jp >= shm->cut_j0 && jp < shm->cut_j1;
        if (c != cut) {
            for (uint8_t k = 0; k < 2; k++)
                if (shm->cut_mask & (1 << k)) ax_cut(ax, k, c ? 1 : 0);
            cut = c;
        }
        if (c)
            for (int k = 0; k < 2; k++)
                if (shm->cut_mask & (1 << k)) shm->withheld[k] += rxn;
        ax_poll(ax, rxbuf, rxn);
        rxn = 0;
        for (int k = 0; k < 2; k++) v[k] = duty[k] * shm->v_bus / 32768.0;
        const double *arg[2] = {shm->xp, v};
        double *res[1] = {y};
        if (plant(arg, res, iw, w, 0)) { fail("the plant step failed", nullptr); return; }
        memcpy(shm->xp, y, sizeof(double) * (size_t)shm->nx);
        if (j % shm->div == 0) {
            int64_t per = j / shm->div - 1;
            memcpy(shm->xp_end[per % PIL_PERIODS], shm->xp, sizeof(double) * (size_t)shm->nx);
        }
        shm->ticks = j;
    }

    void start_tick() {   /* tick j: the axes' tick interrupt on the sensors; replies go out */
        uint16_t qei[2], adc[2];
        sensors(qei, adc);
        ax_isr(ax, qei, adc, duty);
        shm->adc[j % PIL_TICKS][0] = adc[0];
        shm->adc[j % PIL_TICKS][1] = adc[1];
        uint8_t onv[2];
        int16_t d[2];
        int32_t integ[2];
        uint16_t bad[2];
        ax_peek(ax, onv, d, integ, bad);
        for (int k = 0; k < 2; k++) {
            if (onv[k] != on[k]) {
                uint64_t e = shm->ev_n;
                if (e < PIL_EVENTS) {
                    shm->ev[e][0] = j;
                    shm->ev[e][1] = k;
                    shm->ev[e][2] = onv[k];
                    shm->ev_n = e + 1;
                }
                on[k] = onv[k];
            }
        }
        uint8_t out[256];
        uint32_t n = ax_tx(ax, out, sizeof out);
        bool c = j >= shm->cut_j0 && j < shm->cut_j1;
        int64_t now = (int64_t)get_cycles().get();
        for (uint32_t i = 0; i < n; i += (uint32_t)shm->reply_len) {
            uint32_t len = n - i < (uint32_t)shm->reply_len ? n - i : (uint32_t)shm->reply_len;
            if (c && out[i] == 0x5A && len > 1 && (shm->cut_mask & (1 << (out[i + 1] & 1)))) {
                shm->replies_dropped[out[i + 1] & 1]++;
                continue;
            }
            for (uint32_t q = i; q < i + len; q++) {
                uint64_t t = shm->tx_n;
                shm->tx_tick[t % PIL_BYTES] = j;
                shm->tx_byte[t % PIL_BYTES] = out[q];
                shm->tx_n = t + 1;
                tx.push(out[q], now);
            }
        }
        tx.kick();
    }

    void callback() override {   /* the first cycle of tick j */
        if (!running) return;
        if (j > 0) end_tick();
        if (!running) return;
        start_tick();
        j++;
        get_cycles().set_break((guint64)(shm->t0 + j * shm->pc), this);
    }

    static Module *construct(const char *name) {
        return new PilAxes(name ? name : "pilaxes");
    }
};

void UartRx::callback() {
    uint8_t b = 0;                                    /* at the middle of the stop bit */
    for (int i = 0; i < 8; i++)
        if (at(start + bit + bit / 2 + bit * i)) b |= (uint8_t)(1u << i);
    busy = false;
    owner->rx_byte(b);
    if (!level) edge(false);                          /* a start bit began at the stop's end */
}

void Command::set(gint64 v) {
    Integer::set(v);
    if (v == 0) return;
    if (what == 0) m->start();
    else m->kick();
}

Module_Types available_modules[] = {
    {{"pil_axes", "pil_axes"}, PilAxes::construct},
    {{nullptr, nullptr}, nullptr},
};

}  // namespace

extern "C" {
Module_Types *get_mod_list(void) { return available_modules; }
void mod_list(void) {}
}
