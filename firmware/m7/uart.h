/* Polled driver of the CMSDK APB UART (UART0 of mps2-an500, QEMU -serial). */
#ifndef M7_UART_H
#define M7_UART_H
#include <stdint.h>

void uart_init(void);
int uart_rx_ready(void);
uint8_t uart_getc(void);
void uart_putc(uint8_t c);
void uart_write(const uint8_t *data, uint32_t n);

#endif
