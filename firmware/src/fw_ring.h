/* fw_ring.h: single-producer single-consumer byte ring (one ISR side, one background
 * side). Indices are bytes, so each side's update is one atomic store on the PIC. */
#ifndef FW_RING_H
#define FW_RING_H

#include <stdint.h>

#define FW_RING_SIZE(bits) (1u << (bits))

typedef struct {
    volatile uint8_t head; /* written by the producer */
    volatile uint8_t tail; /* written by the consumer */
} fw_ring_t;

static inline uint8_t fw_ring_used(const fw_ring_t *r, uint8_t mask) {
    return (uint8_t)((uint8_t)(r->head - r->tail) & mask);
}
static inline uint8_t fw_ring_free(const fw_ring_t *r, uint8_t mask) {
    return (uint8_t)(mask - fw_ring_used(r, mask)); /* one slot stays empty */
}
static inline uint8_t fw_ring_put(fw_ring_t *r, uint8_t *buf, uint8_t mask, uint8_t b) {
    if (fw_ring_free(r, mask) == 0u) {
        return 0;
    }
    buf[r->head & mask] = b;
    r->head = (uint8_t)((r->head + 1u) & mask);
    return 1;
}
static inline uint8_t fw_ring_get(fw_ring_t *r, const uint8_t *buf, uint8_t mask, uint8_t *b) {
    if (r->head == r->tail) {
        return 0;
    }
    *b = buf[r->tail & mask];
    r->tail = (uint8_t)((r->tail + 1u) & mask);
    return 1;
}

#endif
