/* Stand-in for Teensyduino's EEPROM.h (the EEPROM emulation): the part of its
 * API the generated sketch uses, backed by a RAM array, so that the sketch
 * compiles for the Cortex-M7 and runs on the host in the tests (a "power
 * cycle" of a node keeps this array). Teensy 4.1: 4284 bytes. */
#ifndef TVCFDI_STUB_EEPROM_H
#define TVCFDI_STUB_EEPROM_H

#include <stdint.h>

class EEPROMClass {
public:
    uint8_t bytes[4284];
    int length() { return (int)sizeof bytes; }
    template <typename T> T &get(int idx, T &t)
    {
        uint8_t *p = (uint8_t *)&t;
        for (unsigned k = 0; k < sizeof t; ++k) {
            p[k] = bytes[idx + (int)k];
        }
        return t;
    }
    template <typename T> const T &put(int idx, const T &t)
    {
        const uint8_t *p = (const uint8_t *)&t;
        for (unsigned k = 0; k < sizeof t; ++k) {
            bytes[idx + (int)k] = p[k];
        }
        return t;
    }
};
static EEPROMClass EEPROM __attribute__((unused));

#endif
