/* CMSDK APB UART: DATA 0x00, STATE 0x04 (bit 0 TX full, bit 1 RX full),
 * CTRL 0x08 (bit 0 TX enable, bit 1 RX enable, bit 3 RX interrupt enable),
 * INTCLEAR 0x0C, BAUDDIV 0x10 (>= 16). mps2-an500: UART0..3 at 0x40004000,
 * 0x40005000, 0x40006000, 0x40007000, RX interrupts 0, 2, 4, 18.
 *
 * Waiting sleeps in WFI with interrupts masked (PRIMASK): a pending RX
 * interrupt of a lane enabled in the NVIC wakes the core without a handler;
 * a lane that must not be read now (its frame waits for its turn) has its
 * interrupt disabled, so its unread byte does not keep waking the core.
 *
 * Under QEMU 7.2 the UART takes one byte per main-loop iteration (RX full
 * until the guest reads DATA), and every byte costs a round trip between the
 * I/O thread and the vCPU thread: ~60-80 us. QEMU serves every UART in the
 * same iteration, so lanes in parallel divide the cost (docs/target.md). */
#include "uart.h"

#define REG(lane, off) (*(volatile uint32_t *)(uart_base[lane] + (off)))
#define DATA 0x00u
#define STATE 0x04u
#define CTRL 0x08u
#define INTCLEAR 0x0Cu
#define BAUDDIV 0x10u
#define STATE_TXFULL 0x1u
#define STATE_RXFULL 0x2u
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICER0 (*(volatile uint32_t *)0xE000E180u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)

static const uint32_t uart_base[UART_LANES] = {0x40004000u, 0x40005000u, 0x40006000u, 0x40007000u};
static const uint32_t uart_rx_irq[UART_LANES] = {1u << 0, 1u << 2, 1u << 4, 1u << 18};

void uart_init(void)
{
    uint32_t k;
    __asm volatile("cpsid i" ::: "memory");
    for (k = 0u; k < UART_LANES; ++k) {
        REG(k, BAUDDIV) = 16u;          /* 25 MHz / 16; QEMU does not pace bytes */
        REG(k, CTRL) = 0x3u | 0x8u;
    }
}

int uart_rx_ready(uint32_t lane)
{
    return (REG(lane, STATE) & STATE_RXFULL) != 0u;
}

uint8_t uart_rx(uint32_t lane)
{
    uint8_t c = (uint8_t)REG(lane, DATA);
    REG(lane, INTCLEAR) = 0x2u;
    NVIC_ICPR0 = uart_rx_irq[lane];
    return c;
}

void uart_wait(uint32_t mask)
{
    uint32_t k, on = 0u, off = 0u;
    for (k = 0u; k < UART_LANES; ++k) {
        if ((mask >> k) & 1u) {
            on |= uart_rx_irq[k];
        } else {
            off |= uart_rx_irq[k];
        }
    }
    NVIC_ICER0 = off;
    NVIC_ISER0 = on;
    for (;;) {
        for (k = 0u; k < UART_LANES; ++k) {
            if (((mask >> k) & 1u) && uart_rx_ready(k)) {
                return;
            }
        }
        __asm volatile("wfi" ::: "memory");
    }
}

void uart_write(uint32_t lane, const uint8_t *data, uint32_t n)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        while ((REG(lane, STATE) & STATE_TXFULL) != 0u) {
        }
        REG(lane, DATA) = data[i];
    }
}
