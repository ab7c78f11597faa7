/* fw_port.h: what differs between sdcc (PIC18) and gcc (host). */
#ifndef FW_PORT_H
#define FW_PORT_H

/* sdcc: pointers into RAM (2 bytes, FSR) and tables in program memory, instead of the
 * 3-byte generic pointers and RAM copies of const data */
#if defined(__SDCC)
#define FW_DATA __data
#define FW_CODE __code
#else
#define FW_DATA
#define FW_CODE
#endif

/* message payloads are copied as the byte images of their C structs */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the firmware's message codec assumes a little-endian target"
#endif

#endif
