/* Stand-in for Teensyduino's EEPROM library (tests only, README.md): the
 * 4284-byte emulated EEPROM of the Teensy 4.1. */
#ifndef TVCFDI_STANDIN_EEPROM_H
#define TVCFDI_STANDIN_EEPROM_H

#include <stdint.h>
#include <string.h>

class EEPROMClass {
public:
    uint8_t read(int index);
    void write(int index, uint8_t value);
    void update(int index, uint8_t value) { if (read(index) != value) { write(index, value); } }
    int length(void) { return 4284; }
    template <typename T> T &get(int index, T &t) {
        uint8_t *p = reinterpret_cast<uint8_t *>(&t);
        for (unsigned k = 0; k < sizeof(T); ++k) { p[k] = read(index + (int)k); }
        return t;
    }
    template <typename T> const T &put(int index, const T &t) {
        const uint8_t *p = reinterpret_cast<const uint8_t *>(&t);
        for (unsigned k = 0; k < sizeof(T); ++k) { update(index + (int)k, p[k]); }
        return t;
    }
};

extern EEPROMClass EEPROM;

#endif
