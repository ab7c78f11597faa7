/* hal_pic.h: PIC-only entry points of the HALs, called from the interrupt vectors. */
#ifndef HAL_PIC_H
#define HAL_PIC_H

#include <stdint.h>

/* motion board (hal_pic18f26k22.c) */
uint8_t hal_pic_tick_pending(void);   /* 1 (and cleared) if the motion timer fired */

/* axis boards: the tick's flag is tested in line in the vector (hal_axis_pic.h) */

#endif
