/* hal_pic.h: PIC-only entry points of the HALs, called from the interrupt vectors. */
#ifndef HAL_PIC_H
#define HAL_PIC_H

#include <stdint.h>

/* motion board (hal_pic18f26k22.c) */
uint8_t hal_pic_tick_pending(void);   /* 1 (and cleared) if the motion timer fired */

/* axis boards (hal_axis_pic18f4431.c, hal_axis_pic18f4520.c) */
uint8_t hal_ax_pic_tick_pending(void);/* 1 (and cleared) if the current-loop tick fired */
uint8_t hal_ax_pic_tick_again(void);  /* 1 if it fired again before the tick ended */

#endif
