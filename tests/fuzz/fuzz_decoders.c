/* libFuzzer target: every decoder of the generated frame codec and the node
 * (serial stream, serial frame, CAN message, and the secured ones: reset,
 * stats request, parameter records), under ASan/UBSan. The first byte picks
 * the path; a persistent node keeps state across inputs. Paths 4 and 5 sign
 * the fuzzed bytes with the build's key (tf_auth_sign), so that what lies
 * behind the MAC check (lanes, commands, records) is fuzzed too. */
#include <stddef.h>
#include <stdint.h>

#include <string.h>

#include "tvcfdi_node.h"

static tf_node_t node;
static int ready;
static uint32_t freshness;

/* a secured serial frame: type from b, data = the rest, a fresh valid MAC */
static void signed_serial(const uint8_t *data, uint32_t n, uint8_t b, uint16_t seq)
{
    static const uint8_t types[3] = {TF_TYPE_RESET, TF_TYPE_STATS_REQUEST, TF_TYPE_PARAMETER};
    uint8_t p[TF_MAX_PAYLOAD];
    uint8_t enc[TF_MAX_SERIAL_FRAME];
    uint8_t tx[TF_MAX_SERIAL_FRAME];
    const uint8_t type = types[b % 3u];
    uint32_t k, m;
    if (n + TF_AUTH_TRAILER > TF_MAX_PAYLOAD) {
        n = TF_MAX_PAYLOAD - TF_AUTH_TRAILER;
    }
    memcpy(p, data, n);
    tf_auth_sign(&node.auth, (uint16_t)(TF_AUTH_SERIAL_BASE + type), ++freshness, p, n);
    m = tf_serial_encode(type, seq, p, n + TF_AUTH_TRAILER, enc, sizeof enc);
    for (k = 0u; k < m; ++k) {
        (void)tf_node_serial_byte(&node, enc[k], tx, sizeof tx);
    }
}

/* a secured CAN message (parameter or control, FD or classic segments), valid
 * MAC. Its rolling counters continue the node's sequence for the id (a jump of
 * 1..7, lost frames): a counter the node had taken from a fuzzed frame would
 * drop segment 0 as a duplicate and stitch the rest onto the fuzzed one, which
 * the MAC rightly refuses (tests/test_frames_auth.py). */
static void signed_can(const uint8_t *data, uint32_t n, uint8_t b)
{
    tf_can_frame_t out[TF_MAX_CAN_OUT];
    tf_can_msg_t m;
    uint8_t d[64];
    uint32_t k, len;
    uint8_t first;
    memset(&m, 0, sizeof m);
    m.id = tf_can_id((b & 1u) ? (uint8_t)TF_CAN_KIND_CONTROL : (uint8_t)TF_CAN_KIND_PARAMETER, 0u,
                     (uint8_t)((b >> 1) & 1u));
    first = (uint8_t)(node.can_seq[tf_can_index(m.id)].last + 1u + ((b >> 2) % 7u));
    memcpy(m.secured, data, n < TF_CAN_SECURED_DATA ? n : TF_CAN_SECURED_DATA);
    tf_auth_sign(&node.auth, (uint16_t)m.id, ++freshness, m.secured, TF_CAN_SECURED_DATA);
    for (k = 0u; k < (((b >> 1) & 1u) ? 1u : TF_CAN_SEGMENTS); ++k) {
        m.mux = (uint8_t)k;
        m.counter = (uint8_t)(first + k);
        len = tf_can_encode(&m, d);
        (void)tf_node_can_frame(&node, m.id, d, len, out);
    }
}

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
    if ((data[0] & 4u) != 0u) {
        const uint32_t refused = node.stats.count[TF_STAT_RX_AUTH] + node.stats.count[TF_STAT_RX_STALE];
        if ((data[0] & 1u) != 0u) {
            signed_serial(data + 3, (uint32_t)(size - 3u), data[1], (uint16_t)data[2]);
        } else {
            signed_can(data + 3, (uint32_t)(size - 3u), data[1]);
        }
        if (node.stats.count[TF_STAT_RX_AUTH] + node.stats.count[TF_STAT_RX_STALE] > refused) {
            __builtin_trap();       /* a frame signed with the key and a new freshness is never refused as such */
        }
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
