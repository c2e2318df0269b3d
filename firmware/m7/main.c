/* Cortex-M7 firmware: serial frames from the UART lanes (UART0..3,
 * docs/frames.md: frame sequence s on lane s mod lanes) into the FDI node,
 * which takes them in sequence order; its replies go out on the lane the
 * request came on. A lane holding a frame that waits for its turn is not read
 * (its UART stays full: flow control). With -DM7_BENCH: step the FDI M7_BENCH times on synthetic
 * inputs and exit through semihosting (instruction counting, benchmarks);
 * with -DM7_BENCH_UPDATES=M also M coefficient updates (bench_update.py); with
 * -DM7_BENCH_MACS=M one secured CAN parameter payload signed, then M MAC checks
 * of it (the first taken, the rest stale: each computes the whole MAC; bench_auth.py);
 * with -DM7_BENCH_CHECKS=M M calls of the post-update check after a step
 * (fdi_fly_safe_update_check, bench_update.py), M7_BENCH_CHECK_MODE 0: no check
 * running, 1: axis 0 in its reference window, 2: both axes in probation, 3: a
 * reference window ending (the swap) at every call. */
#include "tvcfdi_node.h"
#include "uart.h"

static tf_node_t node;
static uint8_t tx[TF_MAX_SERIAL_FRAME];
typedef char lanes_fit_the_uarts[(TF_MAX_LANES <= UART_LANES) ? 1 : -1];

#ifdef M7_BENCH
static volatile uint32_t bench_steps = (uint32_t)(M7_BENCH);
#ifdef M7_BENCH_UPDATES
static volatile uint32_t bench_updates = (uint32_t)(M7_BENCH_UPDATES);
#endif
#ifdef M7_BENCH_CHECKS
static volatile uint32_t bench_checks = (uint32_t)(M7_BENCH_CHECKS);
#ifndef M7_BENCH_CHECK_MODE
#define M7_BENCH_CHECK_MODE 0
#endif
#endif
#ifdef M7_BENCH_MACS
static volatile uint32_t bench_macs = (uint32_t)(M7_BENCH_MACS);
static uint8_t secured[TF_CAN_SECURED_BYTES];
#endif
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
#ifdef M7_BENCH_UPDATES
        for (n = 0u; n < bench_updates; ++n) {     /* coefficient recomputations */
            fdi_fly_safe_params_t p = fdi_fly_safe_default_params[n % TF_N_AXES];
            p.k_s *= 1.0 + 0.001 * (double)(n % 7u);
            bench_sink += fdi_fly_safe_update_apply(&node.update, n % TF_N_AXES, &p);
        }
#endif
#ifdef M7_BENCH_CHECKS
        for (k = 0u; k < TF_N_AXES; ++k) {          /* the windows never end within the bench (modes 1, 2) */
            if (((M7_BENCH_CHECK_MODE == 1) && (k == 0u)) || (M7_BENCH_CHECK_MODE == 2)) {
                node.update.check[k].phase = (M7_BENCH_CHECK_MODE == 1) ? FDI_FLY_SAFE_CHECK_REFERENCE
                                                                        : FDI_FLY_SAFE_CHECK_PROBATION;
                node.update.check[k].left = 0xFFFFFFFFu;
                node.update.checking++;
            }
        }
        for (n = 0u; n < bench_checks; ++n) {
            if (M7_BENCH_CHECK_MODE == 3) {         /* axis 0: the last sample of its reference window */
                node.update.check[0].phase = FDI_FLY_SAFE_CHECK_REFERENCE;
                node.update.check[0].left = 1u;
                node.update.checking = 1u;
            }
            fdi_fly_safe_update_check(&node.update, &node.fdi, status);
            bench_sink += node.update.pending;
        }
#endif
#ifdef M7_BENCH_MACS
        for (k = 0u; k < TF_CAN_SECURED_DATA; ++k) {
            secured[k] = (uint8_t)(k * 37u);
        }
        tf_auth_sign(&node.auth, (uint16_t)TF_CAN_ID_FDI_PARAMETER, 1u, secured, TF_CAN_SECURED_DATA);
        for (n = 0u; n < bench_macs; ++n) {
            bench_sink += (uint32_t)tf_auth_check(&node.auth, (uint16_t)TF_CAN_ID_FDI_PARAMETER, secured,
                                                  TF_CAN_SECURED_BYTES);
        }
#endif
        semihost_exit();
    }
#endif
    uart_init();
    for (;;) {
        uint32_t k, lane, n, fed = 0u, ready = 0u;
        for (k = 0u; k < TF_MAX_LANES; ++k) {     /* one byte from every lane that may be read */
            if (tf_node_lane_ready(&node, k) && uart_rx_ready(k)) {
                tf_node_lane_byte(&node, k, uart_rx(k));
                fed = 1u;
            }
        }
        while (tf_node_lane_take(&node, &lane, tx, sizeof tx, &n)) {
            uart_write(lane, tx, n);
        }
        if (!fed) {
            for (k = 0u; k < TF_MAX_LANES; ++k) {
                ready |= (uint32_t)tf_node_lane_ready(&node, k) << k;
            }
            uart_wait(ready);
        }
    }
}
