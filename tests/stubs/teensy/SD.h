/* Stand-in for Teensyduino's SD library (tests only, README.md). */
#ifndef TVCFDI_STANDIN_SD_H
#define TVCFDI_STANDIN_SD_H

#include <stddef.h>
#include <stdint.h>

#define FILE_READ 0
#define FILE_WRITE 1

class File {
public:
    File() : handle_(-1) {}
    explicit File(int handle) : handle_(handle) {}
    size_t write(const uint8_t *buffer, size_t size);
    void flush(void);
    void close(void);
    explicit operator bool() const { return handle_ >= 0; }
private:
    int handle_;
};

class SDClass {
public:
    bool begin(uint8_t cs_pin);
    bool exists(const char *name);
    File open(const char *name, uint8_t mode = FILE_READ);
};

extern SDClass SD;

#endif
