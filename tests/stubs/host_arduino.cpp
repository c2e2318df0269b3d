/* Host definitions of the stand-in Arduino API (Arduino.h, IntervalTimer.h),
 * so that the generated sketch links into a host library in the tests: no
 * pins, no timer, no serial output. */
#include "Arduino.h"
#include "IntervalTimer.h"

usb_serial_class Serial;

extern "C" {
int analogRead(uint8_t pin) { (void)pin; return 0; }
void analogReadResolution(unsigned int bits) { (void)bits; }
uint32_t micros(void) { return 0u; }
uint32_t millis(void) { return 0u; }
void delay(uint32_t ms) { (void)ms; }
}

void usb_serial_class::begin(long baud) { (void)baud; }
void usb_serial_class::print(const char *s) { (void)s; }
void usb_serial_class::print(uint32_t v, int base) { (void)v; (void)base; }
void usb_serial_class::println(const char *s) { (void)s; }
void usb_serial_class::println(uint32_t v, int base) { (void)v; (void)base; }

bool IntervalTimer::begin(void (*funct)(), unsigned int microseconds) { (void)funct; (void)microseconds; return true; }
void IntervalTimer::end() {}
