/* Minimal stand-in for the Teensyduino core's Arduino.h: just the
 * declarations the generated sketch uses, so that it compiles (not links)
 * with arm-none-eabi-g++ in the tests. Not the real API's full surface. */
#ifndef TVCFDI_STUB_ARDUINO_H
#define TVCFDI_STUB_ARDUINO_H

#include <stdint.h>

#define HEX 16
#define DEC 10

extern "C" {
int analogRead(uint8_t pin);
void analogReadResolution(unsigned int bits);
uint32_t micros(void);
uint32_t millis(void);
void delay(uint32_t ms);
}

#if defined(__arm__)
static inline void noInterrupts(void) { __asm__ volatile("cpsid i" ::: "memory"); }
static inline void interrupts(void) { __asm__ volatile("cpsie i" ::: "memory"); }
#else       /* the host run of the sketch's persistence (tests/test_freshness.py) */
static inline void noInterrupts(void) {}
static inline void interrupts(void) {}
#endif

class usb_serial_class {
public:
    void begin(long baud);
    void print(const char *s);
    void print(uint32_t v, int base = DEC);
    void println(const char *s);
    void println(uint32_t v, int base = DEC);
};
extern usb_serial_class Serial;

#endif
