/* Host stand-in for the target: the same FDI node on a file descriptor (the
 * master side of a pseudo-terminal, or any tty). Usage: tty_node FD|PATH */
#define _POSIX_C_SOURCE 200809L
#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include "tvcfdi_node.h"

static tf_node_t node;

int main(int argc, char **argv)
{
    uint8_t buf[256], tx[TF_MAX_SERIAL_FRAME];
    int fd;
    if (argc != 2) {
        return 2;
    }
    fd = (argv[1][0] >= '0' && argv[1][0] <= '9') ? atoi(argv[1]) : open(argv[1], O_RDWR | O_NOCTTY);
    if (fd < 0) {
        return 2;
    }
    tf_node_init(&node);
    for (;;) {
        ssize_t i, n = read(fd, buf, sizeof buf);
        if (n <= 0) {
            return 0;                   /* the harness closed its side */
        }
        for (i = 0; i < n; ++i) {
            uint32_t m = tf_node_serial_byte(&node, buf[i], tx, sizeof tx), off = 0u;
            while (off < m) {
                ssize_t w = write(fd, tx + off, m - off);
                if (w <= 0) {
                    return 1;
                }
                off += (uint32_t)w;
            }
        }
    }
}
