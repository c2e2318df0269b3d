/* Stand-in for the Teensyduino core's Arduino.h (tests only, README.md):
 * the declarations the generated sketch uses. */
#ifndef TVCFDI_STANDIN_ARDUINO_H
#define TVCFDI_STANDIN_ARDUINO_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define HEX 16
#define DEC 10
#define LOW 0
#define HIGH 1
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2
#define BUILTIN_SDCARD 254
#define DMAMEM

extern "C" {
int analogRead(uint8_t pin);
void analogReadResolution(unsigned int bits);
int digitalRead(uint8_t pin);
void pinMode(uint8_t pin, uint8_t mode);
uint32_t micros(void);
uint32_t millis(void);
void delay(uint32_t ms);
void noInterrupts(void);
void interrupts(void);
}

/* Serial ports: USB (Serial) and the hardware UARTs (Serial1..Serial8). */
class HardwareSerial {
public:
    explicit HardwareSerial(int port) : port_(port) {}
    void begin(uint32_t baud);
    int available(void);
    int read(void);
    int availableForWrite(void);
    size_t write(uint8_t byte);
    size_t write(const uint8_t *buffer, size_t size);
    void print(const char *s);
    void println(const char *s);
    int port(void) const { return port_; }
private:
    int port_;
};

class usb_serial_class : public HardwareSerial {
public:
    usb_serial_class() : HardwareSerial(0) {}
    explicit operator bool() const { return true; }
};

extern usb_serial_class Serial;
extern HardwareSerial Serial1;
extern HardwareSerial Serial2;

void setup(void);
void loop(void);

#endif
