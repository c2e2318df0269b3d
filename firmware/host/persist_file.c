/* The node's persistence hooks on a file (docs/frames.md, Persistence), for
 * the host tty program (tty_node --store PATH) and the host library (the CAN
 * transport's device, tests: tf_node_boot(node, "path")). store is the
 * file's path, NUL-terminated; NULL: no storage. Slot s is the n bytes at
 * offset s * n; a store is one pwrite, then fsync before it reports success,
 * so a power loss leaves at most that slot torn (the node's CRC refuses it). */
#define _POSIX_C_SOURCE 200809L
#include <fcntl.h>
#include <stdint.h>
#include <sys/types.h>
#include <unistd.h>

#include "tvcfdi_node.h"

int tf_persist_load(void *store, uint32_t slot, uint8_t *buf, uint32_t n)
{
    ssize_t got;
    int fd;
    if (store == NULL) {
        return -1;
    }
    fd = open((const char *)store, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        return -1;                      /* no file yet: nothing stored */
    }
    got = pread(fd, buf, n, (off_t)slot * (off_t)n);
    (void)close(fd);
    return (got == (ssize_t)n) ? 0 : -1;
}

int tf_persist_store(void *store, uint32_t slot, const uint8_t *buf, uint32_t n)
{
    ssize_t put;
    int fd;
    int ok;
    if (store == NULL) {
        return -1;
    }
    fd = open((const char *)store, O_WRONLY | O_CREAT | O_CLOEXEC, 0600);
    if (fd < 0) {
        return -1;
    }
    put = pwrite(fd, buf, n, (off_t)slot * (off_t)n);
    ok = (put == (ssize_t)n) && (fsync(fd) == 0);
    (void)close(fd);
    return ok ? 0 : -1;
}
