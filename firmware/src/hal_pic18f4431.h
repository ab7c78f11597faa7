/* hal_pic18f4431.h: PIC-only entry points of the HAL (called from the interrupt vectors). */
#ifndef HAL_PIC18F4431_H
#define HAL_PIC18F4431_H

void hal_pic_isr_uart(void); /* low-priority interrupt: EUSART receive and transmit */

#endif
