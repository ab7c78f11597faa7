/* fw_proto.h: the PC <-> PIC serial protocol (frame layout in firmware/README.md).
 *
 *   0xA5 | LEN | ID | SEQ | payload (LEN bytes) | CRC-32 (4 bytes, little-endian)
 *
 * CRC-32/ISO-HDLC (zlib's crc32: reflected 0x04C11DB7, init and xorout 0xFFFFFFFF) over
 * LEN, ID, SEQ and the payload. Every message has a fixed LEN; all integers are
 * little-endian, reals are Q16.16 in int32.
 *
 * Size on the PIC18 (sdcc): one parser (fw_rx) and one counter array (fw_cnt), accessed
 * directly rather than through pointers; a payload is the byte image of its fw_msg_t
 * union member (both targets are little-endian and the members have no padding), so
 * encoding and decoding are byte copies. */
#ifndef FW_PROTO_H
#define FW_PROTO_H

#include <stdint.h>
#include "fw_port.h"
#include "fw_alink.h"  /* fw_crc32 */

#define FW_SYNC 0xA5u
#define FW_HDR_LEN 4u
#define FW_CRC_LEN 4u
#define FW_MAX_PAYLOAD 76u  /* STATUS; TELEMETRY has 48 */
#define FW_TLM_PAYLOAD 48u
#define FW_STATUS_PAYLOAD 76u
#define FW_FRAME_MAX (FW_HDR_LEN + FW_MAX_PAYLOAD + FW_CRC_LEN)
/* receive buffer of the parser: the host also parses telemetry and status; the PIC
 * only parses commands, the largest of which has 24 bytes (32-byte frame). A header whose
 * (ID, LEN) is not a command is dropped before its payload is stored, so a held
 * candidate never exceeds the largest command frame. Saves 24 B of PIC RAM. */
#define FW_CMD_PAYLOAD_MAX 24u
#ifdef FW_HOST
#define FW_RX_FRAME_MAX FW_FRAME_MAX
#else
#define FW_RX_FRAME_MAX (FW_HDR_LEN + FW_CMD_PAYLOAD_MAX + FW_CRC_LEN)
#endif

/* PC -> firmware (commands) */
#define FW_MSG_SET_MODE 0x01u       /* 1: u8 mode */
#define FW_MSG_LYAP_SETPOINT 0x02u  /* 12: q_d[3] = x_d, y_d, phi_d */
#define FW_MSG_CT_SETPOINT 0x03u    /* 24: p_d[2], p_d_dot[2], p_d_ddot[2] */
#define FW_MSG_LYAP_GAINS 0x04u     /* 24: Kp[3], Kd[3] (>= 0) */
#define FW_MSG_CT_GAINS 0x05u       /* 16: Kp[2], Kd[2] (>= 0) */
#define FW_MSG_SET_POSE 0x06u       /* 12: q[3] = x, y, phi (pose from the PC's vision/SLAM) */
#define FW_MSG_HEARTBEAT 0x07u      /* 0 */
#define FW_MSG_GET_STATUS 0x08u     /* 0: asks for one STATUS frame */
/* firmware -> PC */
#define FW_MSG_TELEMETRY 0x81u      /* 48 */
#define FW_MSG_STATUS 0x82u         /* 76 */

#define FW_DIR_CMD 0u  /* parser accepts PC -> firmware messages */
#define FW_DIR_TLM 1u  /* parser accepts firmware -> PC messages (host side) */

#define FW_MODE_IDLE 0u
#define FW_MODE_LYAPUNOV 1u
#define FW_MODE_COMPUTED_TORQUE 2u
#define FW_MODE_FRONT 3u           /* computed torque on the front point (d = 0 mirror) */

/* telemetry flags */
#define FW_FLAG_MOTORS_ON 0x01u     /* current loop drives the bridge */
#define FW_FLAG_LINK_TIMEOUT 0x02u  /* link timed out since the last SET_MODE */
#define FW_FLAG_MOTION_LATE 0x04u   /* a motion step missed its deadline since last telemetry */
#define FW_FLAG_BRIDGE_R 0x08u      /* right axis: its bridge is on (its last reply) */
#define FW_FLAG_BRIDGE_L 0x10u      /* left axis: the same */

typedef uint32_t fw_counter_t;

typedef struct {
    uint32_t tick;           /* motion periods since reset */
    uint8_t mode;
    uint8_t flags;
    uint8_t last_seq;
    uint8_t reserved;
    int32_t q[3];            /* pose x, y [m], phi [rad], Q16 */
    int32_t eta[2];          /* forward speed [m/s], yaw rate [rad/s], Q16 */
    int32_t i_meas[2];       /* measured currents right, left [A], Q16 */
    int32_t i_ref[2];        /* current references [A], Q16 */
    int16_t duty[2];         /* duty, fraction of bus voltage, Q15 */
} fw_telemetry_t;

/* the status counters, in the order of the STATUS message (fw_cnt[FW_CNT_...]) */
#define FW_CNT_RX_FRAMES 0u       /* frames with a good header and CRC */
#define FW_CNT_RX_BAD_HEADER 1u   /* candidates dropped: unknown ID or LEN not that ID's */
#define FW_CNT_RX_BAD_CRC 2u      /* candidates dropped: CRC mismatch */
#define FW_CNT_RX_TRUNCATED 3u    /* candidates dropped: line went quiet before their end */
#define FW_CNT_RX_BAD_MSG 4u      /* good frames dropped: content out of range */
#define FW_CNT_RX_NOISE 5u        /* bytes skipped while looking for 0xA5 */
#define FW_CNT_RX_OVERFLOW 6u     /* bytes lost because the receive buffer was full (+ the HAL's) */
#define FW_CNT_TX_DROPPED 7u      /* frames not sent because the send buffer was full */
#define FW_CNT_MOTION_LATE 8u     /* motion steps that ended after the next release */
#define FW_CNT_MOTION_SKIPPED 9u  /* motion releases never served */
#define FW_CNT_CURRENT_OVERRUN 10u /* current-loop ticks that overran, both axes (their replies) */
#define FW_CNT_LINK_TIMEOUTS 11u  /* times the link watchdog zeroed the motors; ISR */
#define FW_CNT_AXIS_TIMEOUTS_R 12u /* motion periods without a valid reply of the right axis */
#define FW_CNT_AXIS_TIMEOUTS_L 13u /* ... of the left axis */
#define FW_CNT_AXIS_STALE 14u     /* valid replies to an older request, dropped */
#define FW_CNT_AXIS_TX_DROPPED 15u /* requests not sent: the bus was still busy */
#define FW_CNT_AXIS_RX_BAD 16u    /* axis-link candidates dropped (header, CRC) and bytes skipped */
#define FW_CNT_AXIS_LINK_BAD_R 17u /* the right axis's own count of bad frames and missed requests */
#define FW_CNT_AXIS_LINK_BAD_L 18u /* ... the left axis's */
#define FW_N_COUNTERS 19
#ifndef FW_HOST
extern fw_counter_t fw_cnt[FW_N_COUNTERS];
#endif

typedef struct {
    fw_counter_t rx_frames;
    fw_counter_t rx_bad_header;
    fw_counter_t rx_bad_crc;
    fw_counter_t rx_truncated;
    fw_counter_t rx_bad_msg;
    fw_counter_t rx_noise;
    fw_counter_t rx_overflow;
    fw_counter_t tx_dropped;
    fw_counter_t motion_late;
    fw_counter_t motion_skipped;
    fw_counter_t current_overrun;
    fw_counter_t link_timeouts;
    fw_counter_t axis_timeouts_r;
    fw_counter_t axis_timeouts_l;
    fw_counter_t axis_stale;
    fw_counter_t axis_tx_dropped;
    fw_counter_t axis_rx_bad;
    fw_counter_t axis_link_bad_r;
    fw_counter_t axis_link_bad_l;
} fw_status_t;

/* the command payloads (PC -> PIC), one member per message: shared by fw_msg_t (host) and
 * fw_cmd_t (the PIC's receive buffer) so the two layouts cannot drift apart */
#define FW_CMD_MEMBERS \
    uint8_t mode; \
    int32_t q_d[3]; \
    struct { int32_t p_d[2]; int32_t p_d_dot[2]; int32_t p_d_ddot[2]; } ct_sp; \
    struct { int32_t kp[3]; int32_t kd[3]; } lyap_gains; \
    struct { int32_t kp[2]; int32_t kd[2]; } ct_gains; \
    int32_t pose[3];

typedef struct {
    uint8_t id;
    uint8_t seq;
    union {                  /* the payload's byte image (little-endian, no padding) */
        FW_CMD_MEMBERS
        fw_telemetry_t tlm;
        fw_status_t status;
        int32_t i32[FW_MAX_PAYLOAD / 4u];
        uint8_t b[FW_MAX_PAYLOAD];
    } u;
} fw_msg_t;

/* the frame being sent (TELEMETRY, STATUS), built in place: the PIC
 * sends straight from it (hal_uart_write keeps the pointer) */
typedef union {
    uint8_t b[FW_FRAME_MAX];
    struct { uint8_t hdr[FW_HDR_LEN]; fw_telemetry_t tlm; } t;
    struct { uint8_t hdr[FW_HDR_LEN]; fw_status_t status; } s;
} fw_tx_t;
#ifndef FW_HOST
extern fw_tx_t fw_tx;
#endif

/* a command's payload (the byte image, as fw_msg_t's union) */
typedef union {
    FW_CMD_MEMBERS
    int32_t i32[FW_CMD_PAYLOAD_MAX / 4u];
    uint8_t b[FW_CMD_PAYLOAD_MAX];
} fw_cmd_t;

/* the receiver; after fw_parser_poll returned 1 the frame is u.buf[0 .. 8 + LEN), and a
 * command's payload is u.f.cmd: the firmware handles it from there (no copy) */
typedef struct {
    union {
        uint8_t buf[FW_RX_FRAME_MAX];
        struct { uint8_t hdr[FW_HDR_LEN]; fw_cmd_t cmd; } f;
    } u;
    uint8_t n;        /* bytes held */
    uint8_t consume;  /* bytes of the frame last returned, dropped at the next poll */
    uint8_t dir;
} fw_parser_t;
#ifdef FW_HOST
/* host: the protocol's state of the instance being run (fw_host_api.c sets the pointer) */
typedef struct {
    fw_parser_t rx;
    fw_tx_t tx;
    fw_counter_t cnt[FW_N_COUNTERS];
} fw_proto_inst_t;
extern FW_HOST_TLS fw_proto_inst_t *fw_proto_cur;
#define fw_rx (fw_proto_cur->rx)
#define fw_tx (fw_proto_cur->tx)
#define fw_cnt (fw_proto_cur->cnt)
#else
extern fw_parser_t fw_rx;
#endif

/* fw_cnt[i]++, background only: the tick interrupt increments its own two counters in line
 * (no routine is shared with an interrupt); each counter is written by one side only. */
void fw_cnt_inc(uint8_t i);
/* n bytes from s to d (ascending: d <= s may overlap) */
void fw_copy(uint8_t FW_DATA *d, const uint8_t FW_DATA *s, uint8_t n);
/* fw_crc32 (CRC-32 of both links): declared once, in fw_alink.h */
/* payload length of a message, or -1 if id is not a message of direction dir (host;
 * the PIC's parser looks the commands up directly) */
int16_t fw_msg_len(uint8_t id, uint8_t dir);

/* empties fw_rx (the counters in fw_cnt are cleared by fw_init) */
void fw_parser_init(uint8_t dir);
/* Append one received byte; then call fw_parser_poll until it returns 0. */
void fw_parser_push(uint8_t b);
/* 1 when a frame with a good header and CRC is complete (in fw_rx.buf). Candidates that
 * fail are dropped one byte at a time, so a good frame that starts inside a bad one is
 * still found. flush = 1: the line went quiet, a candidate still incomplete will not
 * complete and is dropped too (counted as truncated). Call until it returns 0. */
uint8_t fw_parser_poll(uint8_t flush);

/* header and CRC around the payload of id already in fw_tx; returns the frame length */
uint8_t fw_tx_finish(uint8_t id, uint8_t seq);
/* host: frame bytes for any message into out (FW_FRAME_MAX bytes); returns the length, 0
 * if id unknown */
uint8_t fw_msg_encode(const fw_msg_t *m, uint8_t *out);
/* the frame fw_parser_poll returned: 0 if its content is valid, 1 if out of range (mode > 3,
 * gains < 0) */
uint8_t fw_frame_check(void);
/* host: the same frame -> *m, and the same result */
uint8_t fw_msg_decode(fw_msg_t *m);

#endif
