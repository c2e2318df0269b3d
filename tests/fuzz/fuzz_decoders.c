/* libFuzzer target: every decoder of the generated frame codec and the node
 * (serial stream, serial frame, CAN message), under ASan/UBSan. The first
 * byte picks the path; a persistent node keeps state across inputs. */
#include <stddef.h>
#include <stdint.h>

#include "tvcfdi_node.h"

static tf_node_t node;
static int ready;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t tx[TF_MAX_SERIAL_FRAME];
    tf_can_frame_t out[TF_MAX_CAN_OUT];
    tf_serial_frame_t f;
    tf_can_msg_t m;
    size_t i;
    if (!ready) {
        tf_node_init(&node);
        ready = 1;
    }
    if (size < 3u) {
        return 0;
    }
    switch (data[0] & 3u) {
    case 0:
        for (i = 1; i < size; ++i) {
            (void)tf_node_serial_byte(&node, data[i], tx, sizeof tx);
        }
        break;
    case 1:
        (void)tf_serial_decode(data + 1, (uint32_t)(size - 1u), &f);
        break;
    case 2: {
        uint32_t id = (uint32_t)data[1] | ((uint32_t)(data[2] & 7u) << 8);
        uint32_t len = (uint32_t)(size - 3u) > 64u ? 64u : (uint32_t)(size - 3u);
        (void)tf_can_decode(id, data + 3, len, &m);
        (void)tf_node_can_frame(&node, id, data + 3, len, out);
        break;
    }
    default: {
        uint8_t enc[TF_MAX_SERIAL_FRAME];
        uint32_t n = tf_serial_encode(data[1], (uint16_t)data[2], data + 3,
                                      (uint32_t)(size - 3u), enc, sizeof enc);
        if (n > 1u && tf_serial_decode(enc, n - 1u, &f) == TF_OK && f.len != (uint32_t)(size - 3u)) {
            __builtin_trap();       /* a valid frame must round-trip its payload length */
        }
        break;
    }
    }
    return 0;
}
