/* Polled driver of the CMSDK APB UARTs of mps2-an500 (QEMU -serial, one per
 * lane): UART0..UART3 are lanes 0..3 of the serial link (docs/frames.md). */
#ifndef M7_UART_H
#define M7_UART_H
#include <stdint.h>

#define UART_LANES 4u

void uart_init(void);
int uart_rx_ready(uint32_t lane);
/* The received byte of a lane (call when uart_rx_ready). */
uint8_t uart_rx(uint32_t lane);
void uart_write(uint32_t lane, const uint8_t *data, uint32_t n);
/* Sleep (WFI) until one of the lanes in `mask` (bit per lane) has a byte. */
void uart_wait(uint32_t mask);

#endif
