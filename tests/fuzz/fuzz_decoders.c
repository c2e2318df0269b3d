/* libFuzzer target: every decoder of the generated frame codec and the node
 * (serial stream, serial frame, CAN message, and the secured ones: reset,
 * stats request, parameter records; the resynchronisation's challenge and
 * sync, serial and CAN; the persisted record read at power-on), under
 * ASan/UBSan. The first byte picks the path; a persistent node keeps state
 * across inputs. Paths 4-7 sign the fuzzed bytes with the build's key
 * (tf_auth_sign), so that what lies behind the MAC check (lanes, commands,
 * records) is fuzzed too; the node is resynchronised by a signed sync frame
 * whenever the harness's counter has no room left. Paths 8-11: fuzzed bytes as
 * a slot of the store, then a power-on; a signed sync naming a fuzzed counter;
 * fuzzed challenge and sync messages on CAN; and on serial. */
#include <stddef.h>
#include <stdint.h>

#include <string.h>

#include "tvcfdi_node.h"

static tf_node_t node;
static int ready;
static uint32_t freshness;

/* the store: two slots in RAM, the node's persistence hooks */
static uint8_t slots[TF_PERSIST_SLOTS][TF_PERSIST_BYTES];
static uint8_t written[TF_PERSIST_SLOTS];

int tf_persist_load(void *store, uint32_t slot, uint8_t *buf, uint32_t n)
{
    (void)store;
    if ((slot >= TF_PERSIST_SLOTS) || (n != TF_PERSIST_BYTES) || !written[slot]) {
        return -1;
    }
    memcpy(buf, slots[slot], n);
    return 0;
}

int tf_persist_store(void *store, uint32_t slot, const uint8_t *buf, uint32_t n)
{
    (void)store;
    if ((slot >= TF_PERSIST_SLOTS) || (n != TF_PERSIST_BYTES)) {
        __builtin_trap();           /* the node only ever writes whole records into its two slots */
    }
    memcpy(slots[slot], buf, n);
    written[slot] = 1u;
    return 0;
}

static void serial_frame(uint8_t type, uint16_t seq, const uint8_t *p, uint32_t n)
{
    uint8_t enc[TF_MAX_SERIAL_FRAME];
    uint8_t tx[TF_MAX_SERIAL_FRAME];
    uint32_t k;
    const uint32_t m = tf_serial_encode(type, seq, p, n, enc, sizeof enc);
    (void)tf_node_serial_byte(&node, 0u, tx, sizeof tx);    /* a delimiter first: ends what a fuzzed path left */
    for (k = 0u; k < m; ++k) {
        (void)tf_node_serial_byte(&node, enc[k], tx, sizeof tx);
    }
}

/* a signed sync for the node's epoch: its last counter becomes last; 1 if taken */
static int signed_sync(uint32_t last)
{
    uint8_t p[TF_SYNC_PAYLOAD];
    const uint32_t epoch = node.auth.epoch;
    const int single = (node.lanes == 1u);     /* else lane 0 may hold a frame waiting for its turn */
    tf_put_u32(p, last);
    tf_put_u32(&p[4], epoch);
    tf_auth_mac(&node.auth, (uint16_t)(TF_AUTH_SERIAL_BASE + TF_TYPE_SYNC), epoch, epoch, p, 4u, &p[8]);
    serial_frame(TF_TYPE_SYNC, 0u, p, TF_SYNC_PAYLOAD);
    if ((node.auth.epoch == epoch + 1u) && (node.auth.last == last) && node.auth.synced) {
        return 1;
    }
    if (single && (epoch != TF_EPOCH_MAX)) {
        __builtin_trap();           /* an authentic sync for the current epoch is always taken */
    }
    return 0;
}

/* 1 when the harness's next counter is fresh for the node (resynchronised if need be) */
static int in_step(void)
{
    if (node.auth.synced && (freshness >= node.auth.last) && (freshness < 0xFFFFFF00u)) {
        return 1;
    }
    if (signed_sync(0u) == 0) {
        return 0;                   /* the last epoch restored from the store, or lane 0 busy */
    }
    freshness = 0u;
    return 1;
}

/* a secured serial frame: type from b, data = the rest, a fresh valid MAC */
static void signed_serial(const uint8_t *data, uint32_t n, uint8_t b, uint16_t seq)
{
    static const uint8_t types[3] = {TF_TYPE_RESET, TF_TYPE_STATS_REQUEST, TF_TYPE_PARAMETER};
    uint8_t p[TF_MAX_PAYLOAD];
    const uint8_t type = types[b % 3u];
    if (n + TF_AUTH_TRAILER > TF_MAX_PAYLOAD) {
        n = TF_MAX_PAYLOAD - TF_AUTH_TRAILER;
    }
    memcpy(p, data, n);
    tf_auth_sign(&node.auth, (uint16_t)(TF_AUTH_SERIAL_BASE + type), ++freshness, p, n);
    serial_frame(type, seq, p, n + TF_AUTH_TRAILER);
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
    if ((b & 1u) && ((tf_get_u16(m.secured) == TF_CAN_COMMAND_CHALLENGE) ||
                     (tf_get_u16(m.secured) == TF_CAN_COMMAND_SYNC))) {
        m.secured[0] ^= 0x80u;      /* those have their own paths: a signed frame here is a secured command */
    }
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
        tf_node_boot(&node, NULL);      /* an empty store: not synchronised until in_step() */
        ready = 1;
    }
    if (size < 3u) {
        return 0;
    }
    if ((data[0] & 8u) != 0u) {
        uint8_t p[TF_MAX_PAYLOAD];
        const uint32_t n = ((uint32_t)(size - 3u) > TF_MAX_PAYLOAD) ? TF_MAX_PAYLOAD : (uint32_t)(size - 3u);
        switch (data[0] & 3u) {
        case 0:                     /* a slot of the store, then a power-on: the record's decoder */
            memset(slots[data[1] & 1u], 0, TF_PERSIST_BYTES);
            memcpy(slots[data[1] & 1u], data + 3, n < TF_PERSIST_BYTES ? n : TF_PERSIST_BYTES);
            written[data[1] & 1u] = (uint8_t)((data[2] & 1u) != 0u);
            tf_node_boot(&node, NULL);
            freshness = node.auth.last;
            break;
        case 1:                     /* a signed sync naming a fuzzed counter */
            if ((size >= 7u) && (signed_sync(tf_get_u32(data + 3)) != 0)) {
                freshness = node.auth.last;
            }
            break;
        case 2: {                   /* challenge and sync on CAN, fuzzed (unsigned) */
            tf_can_frame_t out[TF_MAX_CAN_OUT];
            tf_can_msg_t m;
            uint8_t d[64];
            uint32_t k, len;
            memset(&m, 0, sizeof m);
            m.id = tf_can_id((uint8_t)TF_CAN_KIND_CONTROL, 0u, (uint8_t)(data[1] & 1u));
            memcpy(m.secured, data + 3, n < TF_CAN_SECURED_BYTES ? n : TF_CAN_SECURED_BYTES);
            tf_put_u16(m.secured, (uint16_t)(((data[1] >> 1) & 1u) ? TF_CAN_COMMAND_SYNC : TF_CAN_COMMAND_CHALLENGE));
            for (k = 0u; k < ((data[1] & 1u) ? 1u : TF_CAN_SEGMENTS); ++k) {
                m.mux = (uint8_t)k;
                m.counter = (uint8_t)(data[2] + k);
                len = tf_can_encode(&m, d);
                (void)tf_node_can_frame(&node, m.id, d, len, out);
            }
            break;
        }
        default:                    /* challenge and sync on serial, fuzzed payloads */
            memcpy(p, data + 3, n);
            serial_frame((data[1] & 1u) ? TF_TYPE_SYNC : TF_TYPE_CHALLENGE, (uint16_t)data[2], p, n);
            break;
        }
        return 0;
    }
    if ((data[0] & 4u) != 0u) {
        const uint32_t refused = node.stats.count[TF_STAT_RX_AUTH] + node.stats.count[TF_STAT_RX_STALE];
        if (in_step() == 0) {
            return 0;
        }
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
