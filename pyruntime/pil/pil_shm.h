/* pil_shm.h: the shared memory between the PIL runner (pyruntime/pil/modloop.py, which
 * mirrors this layout with ctypes and checks its size) and the gpsim module that runs the
 * axes and the motor plant inside gpsim (pil_gpsim_module.cc). One file on tmpfs, mapped by
 * both. The runner writes the configuration and the PC's bytes; the module writes what it
 * did, tick by tick. Rings are indexed by an absolute count modulo their length; the
 * runner reads them at every stop, well before they wrap (it checks). */
#ifndef PIL_SHM_H
#define PIL_SHM_H

#include <stdint.h>

#define PIL_SHM_MAGIC 0x314C4950u /* "PIL1" */
#define PIL_NX_MAX 32             /* plant state size at most */
#define PIL_TICKS 65536           /* per-tick ring (a power of 2) */
#define PIL_PERIODS 8192          /* per-period ring: the plant state at each period's end */
#define PIL_BYTES 65536           /* byte rings: axis-link bytes each way, PC bytes in */
#define PIL_EVENTS 4096           /* bridge changes */

typedef struct {
    /* --- written by the runner before the module starts */
    uint32_t magic, size;         /* PIL_SHM_MAGIC, sizeof(pil_shm_t) */
    int64_t t0;                   /* cycle at which tick 0 starts */
    int64_t pc;                   /* cycles per current tick */
    int64_t div;                  /* ticks per motion period */
    int64_t ax_bit;               /* cycles per bit on the axis link */
    int64_t pc_bit;               /* cycles per bit on the PC link */
    int32_t nx, nv;               /* plant state size, plant inputs (one per wheel: 2) */
    int32_t th0, i0;              /* offsets of the wheel angles and the currents in xp */
    int32_t adc_max, pad0;
    double counts_per_rad, adc_k, adc_zero, v_bus;
    int64_t cut_j0, cut_j1;       /* axis-link outage over ticks [cut_j0, cut_j1) */
    int32_t cut_mask, reply_len;  /* axes cut (bit k: axis k); an axis reply's bytes */
    int32_t tap_tx, tap_step;     /* taps: the PC UART's TXREG, the motion step's ms_rel (-1: none) */
    char axes_so[512], plant_so[512];
    double xp0[PIL_NX_MAX];
    /* --- the PC's bytes to the image: the runner appends, the module sends each from its
     * cycle on (or as soon as the line is free); pct_n below counts those taken */
    uint64_t pcq_n;               /* bytes appended so far */
    int64_t pcq_cycle[PIL_BYTES];
    uint8_t pcq_byte[PIL_BYTES];
    /* --- written by the module */
    int64_t ticks;                /* ticks finished (their plant step done) */
    double xp[PIL_NX_MAX];        /* the plant's state now */
    uint16_t adc[PIL_TICKS][2];   /* each tick's ADC counts (at its start) */
    double xp_end[PIL_PERIODS][PIL_NX_MAX];   /* the state at each period's end */
    uint64_t rx_n;                /* axis-link bytes from the image */
    int64_t rx_tick[PIL_BYTES];   /* the tick in which each byte's stop bit was sampled */
    uint8_t rx_byte[PIL_BYTES];
    uint64_t tx_n;                /* reply bytes the axes put on the line */
    int64_t tx_tick[PIL_BYTES];
    uint8_t tx_byte[PIL_BYTES];
    uint64_t withheld[2];         /* request bytes an outage kept from each axis */
    uint64_t replies_dropped[2];  /* replies an outage kept from the image */
    uint64_t ev_n;                /* bridge changes: (tick, axis, on) */
    int64_t ev[PIL_EVENTS][3];
    uint64_t pcb_n;               /* the image's writes of its PC UART's TXREG: (cycle, byte) */
    int64_t pcb_cycle[PIL_BYTES];
    uint8_t pcb_byte[PIL_BYTES];
    uint64_t pct_n;               /* the cycle each PC byte was taken by the line (its start bit
                                   * one bit time later: pil_gpsim_module.cc UartTx) */
    int64_t pct_cycle[PIL_BYTES];
    uint64_t st_n;                /* accesses of ms_rel: (cycle, 1 write / 0 read) */
    int64_t st[PIL_BYTES][2];
    char error[256];              /* the module's one-line error, "" while none */
} pil_shm_t;

#endif
