/* Cortex-M7 firmware: serial frames from UART0 into the FDI node, its reply
 * frames back out. With -DM7_BENCH: step the FDI M7_BENCH times on synthetic
 * inputs and exit through semihosting (instruction counting, benchmarks). */
#include "tvcfdi_node.h"
#include "uart.h"

static tf_node_t node;
static uint8_t tx[TF_MAX_SERIAL_FRAME];

#ifdef M7_BENCH
static volatile uint32_t bench_steps = (uint32_t)(M7_BENCH);
static float raw[TF_N_INPUTS_TOTAL];
static float res[TF_N_RESIDUALS_TOTAL];
static uint32_t status[TF_N_STATUS_TOTAL];
volatile uint32_t bench_sink;

static void semihost_exit(void)
{
    register uint32_t r0 __asm("r0") = 0x18u;       /* SYS_EXIT */
    register uint32_t r1 __asm("r1") = 0x20026u;    /* ADP_Stopped_ApplicationExit */
    __asm volatile("bkpt 0xAB" : : "r"(r0), "r"(r1) : "memory");
}
#endif

int main(void)
{
    tf_node_init(&node);
#ifdef M7_BENCH
    {
        uint32_t n, k;
        for (n = 0u; n < bench_steps; ++n) {
            for (k = 0u; k < TF_N_INPUTS_TOTAL; ++k) {
                raw[k] = 0.001f * (float)((n * 7u + k * 13u) % 97u);
            }
            tf_node_step(&node, raw, res, status);
            bench_sink += status[0];
        }
        semihost_exit();
    }
#endif
    uart_init();
    for (;;) {
        uint32_t n = tf_node_serial_byte(&node, uart_getc(), tx, sizeof tx);
        uart_write(tx, n);
    }
}
