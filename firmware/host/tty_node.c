/* Host stand-in for the target: the same FDI node on file descriptors (the
 * master sides of pseudo-terminals, or any ttys), one per lane (docs/frames.md:
 * frame sequence s on lane s mod lanes).
 * Usage: tty_node [--store FILE] FD|PATH [FD|PATH...]
 * --store: the node's freshness state and revisions persist in FILE
 * (persist_file.c; docs/frames.md, Persistence): a later tty_node on the same
 * FILE is the same node after a power cycle. Without it the node has no store.
 * A lane whose frame waits for its turn is not read until the turn comes. */
#define _POSIX_C_SOURCE 200809L
#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "tvcfdi_node.h"

static tf_node_t node;

typedef struct {
    int fd;
    uint8_t buf[256];
    ssize_t n, off;
} lane_t;

static int write_all(int fd, const uint8_t *p, uint32_t m)
{
    uint32_t off = 0u;
    while (off < m) {
        ssize_t w = write(fd, p + off, m - off);
        if (w <= 0) {
            return 1;
        }
        off += (uint32_t)w;
    }
    return 0;
}

int main(int argc, char **argv)
{
    static lane_t lanes[TF_MAX_LANES];
    uint8_t tx[TF_MAX_SERIAL_FRAME];
    struct pollfd pfd[TF_MAX_LANES];
    char *store = NULL;
    int k, first = 1, nl;
    if (argc > 2 && strcmp(argv[1], "--store") == 0) {
        store = argv[2];
        first = 3;
    }
    nl = argc - first;
    if (nl < 1 || nl > (int)TF_MAX_LANES) {
        return 2;
    }
    for (k = 0; k < nl; ++k) {
        const char *a = argv[k + first];
        lanes[k].fd = (a[0] >= '0' && a[0] <= '9') ? atoi(a) : open(a, O_RDWR | O_NOCTTY);
        if (lanes[k].fd < 0) {
            return 2;
        }
    }
    tf_node_boot(&node, store);
    for (;;) {
        uint32_t lane, m;
        int fed = 0;
        for (k = 0; k < nl; ++k) {              /* buffered bytes into every lane that may take them */
            lane_t *l = &lanes[k];
            while (l->off < l->n && tf_node_lane_ready(&node, (uint32_t)k)) {
                tf_node_lane_byte(&node, (uint32_t)k, l->buf[l->off++]);
                fed = 1;
            }
        }
        while (tf_node_lane_take(&node, &lane, tx, sizeof tx, &m)) {
            if ((int)lane < nl && write_all(lanes[lane].fd, tx, m)) {
                return 1;
            }
        }
        if (fed) {
            continue;
        }
        for (k = 0; k < nl; ++k) {              /* wait for the lanes that have room */
            int want = lanes[k].off >= lanes[k].n && tf_node_lane_ready(&node, (uint32_t)k);
            pfd[k].fd = want ? lanes[k].fd : -1;
            pfd[k].events = POLLIN;
            pfd[k].revents = 0;
        }
        if (poll(pfd, (nfds_t)nl, -1) < 0) {
            return 1;
        }
        for (k = 0; k < nl; ++k) {
            if (pfd[k].fd >= 0 && (pfd[k].revents & (POLLIN | POLLHUP | POLLERR))) {
                ssize_t n = read(lanes[k].fd, lanes[k].buf, sizeof lanes[k].buf);
                if (n <= 0) {
                    return 0;                   /* the harness closed its side */
                }
                lanes[k].n = n;
                lanes[k].off = 0;
            }
        }
    }
}
