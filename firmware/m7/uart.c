/* CMSDK APB UART: DATA 0x00, STATE 0x04 (bit 0 TX full, bit 1 RX full),
 * CTRL 0x08 (bit 0 TX enable, bit 1 RX enable, bit 3 RX interrupt enable),
 * INTCLEAR 0x0C, BAUDDIV 0x10 (>= 16). Reception sleeps in WFI with
 * interrupts masked (PRIMASK): the pending UART0 RX interrupt (IRQ 0 on
 * mps2-an500) wakes the core without a handler. Under QEMU this matters: a
 * core spinning on STATE starves the emulator's I/O thread. */
#include "uart.h"

#define UART0_BASE 0x40004000u
#define UART_DATA (*(volatile uint32_t *)(UART0_BASE + 0x00u))
#define UART_STATE (*(volatile uint32_t *)(UART0_BASE + 0x04u))
#define UART_CTRL (*(volatile uint32_t *)(UART0_BASE + 0x08u))
#define UART_INTCLEAR (*(volatile uint32_t *)(UART0_BASE + 0x0Cu))
#define UART_BAUDDIV (*(volatile uint32_t *)(UART0_BASE + 0x10u))
#define STATE_TXFULL 0x1u
#define STATE_RXFULL 0x2u
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)
#define UART0_RX_IRQ_BIT 0x1u

void uart_init(void)
{
    UART_BAUDDIV = 16u;                 /* 25 MHz / 16; QEMU does not pace bytes */
    UART_CTRL = 0x3u | 0x8u;
    __asm volatile("cpsid i" ::: "memory");
    NVIC_ISER0 = UART0_RX_IRQ_BIT;
}

int uart_rx_ready(void)
{
    return (UART_STATE & STATE_RXFULL) != 0u;
}

uint8_t uart_getc(void)
{
    uint8_t c;
    while (!uart_rx_ready()) {
        __asm volatile("wfi" ::: "memory");
    }
    c = (uint8_t)UART_DATA;
    UART_INTCLEAR = 0x2u;
    NVIC_ICPR0 = UART0_RX_IRQ_BIT;
    return c;
}

void uart_putc(uint8_t c)
{
    while ((UART_STATE & STATE_TXFULL) != 0u) {
    }
    UART_DATA = c;
}

void uart_write(const uint8_t *data, uint32_t n)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        uart_putc(data[i]);
    }
}
