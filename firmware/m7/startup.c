/* Cortex-M7 startup for QEMU mps2-an500: vector table, .data/.bss set-up,
 * FPU enabled (CPACR CP10/CP11 full access) before any float instruction. */
#include <stdint.h>

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end;
/* declared as a function so that the table holds only function pointers (ISO C) */
extern void _stack_top(void);
extern int main(void);
void reset_handler(void);
void default_handler(void);

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

__attribute__((section(".vectors"), used))
static void (*const vectors[16])(void) = {
    _stack_top, reset_handler,
    default_handler, default_handler, default_handler, default_handler, default_handler,
    0, 0, 0, 0, default_handler, default_handler, 0, default_handler, default_handler,
};

void default_handler(void)
{
    for (;;) {
    }
}

void reset_handler(void)
{
    uint32_t *src = &_data_load, *dst = &_data_start;
    while (dst < &_data_end) {
        *dst++ = *src++;
    }
    for (dst = &_bss_start; dst < &_bss_end; ++dst) {
        *dst = 0u;
    }
    SCB_CPACR |= (0xFu << 20);          /* CP10, CP11: full access */
    __asm volatile("dsb\n\tisb" ::: "memory");
    (void)main();
    for (;;) {
    }
}
