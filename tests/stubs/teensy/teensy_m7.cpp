/* Link-only stand-in of the Teensyduino core for the Cortex-M7 (tests only,
 * README.md): every function the sketch calls, with bodies that touch
 * volatile state so nothing is optimised away, and a main() that runs
 * setup() then loop() as the core does. Proves the sketch compiles and
 * links for the target, not that it runs there. */
#include <Arduino.h>
#include <EEPROM.h>
#include <Encoder.h>
#include <IntervalTimer.h>
#include <SD.h>

static volatile uint32_t fake_register;
static void (*volatile timer_callback)(void);

extern "C" {
int analogRead(uint8_t pin) { return (int)(fake_register + pin); }
void analogReadResolution(unsigned int bits) { fake_register = bits; }
int digitalRead(uint8_t pin) { return (int)((fake_register >> (pin & 31u)) & 1u); }
void pinMode(uint8_t pin, uint8_t mode) { fake_register = (uint32_t)pin + mode; }
uint32_t micros(void) { return fake_register; }
uint32_t millis(void) { return fake_register / 1000u; }
void delay(uint32_t ms) { fake_register += ms; }
void noInterrupts(void) { __asm__ volatile("cpsid i" ::: "memory"); }
void interrupts(void) { __asm__ volatile("cpsie i" ::: "memory"); }
}

void HardwareSerial::begin(uint32_t baud) { fake_register = baud; }
int HardwareSerial::available(void) { return (int)(fake_register & 1u); }
int HardwareSerial::read(void) { return (int)(fake_register & 0xFFu); }
int HardwareSerial::availableForWrite(void) { return 4096; }
size_t HardwareSerial::write(uint8_t byte) { fake_register = byte; return 1u; }
size_t HardwareSerial::write(const uint8_t *buffer, size_t size)
{
    for (size_t k = 0; k < size; ++k) {
        fake_register = buffer[k];
    }
    return size;
}
void HardwareSerial::print(const char *s) { fake_register = (uint32_t)(uintptr_t)s; }
void HardwareSerial::println(const char *s) { fake_register = (uint32_t)(uintptr_t)s; }

usb_serial_class Serial;
HardwareSerial Serial1(1);
HardwareSerial Serial2(2);

bool IntervalTimer::begin(void (*funct)(), unsigned int microseconds)
{
    timer_callback = funct;
    fake_register = microseconds;
    return true;
}
void IntervalTimer::end(void) { timer_callback = 0; }

size_t File::write(const uint8_t *buffer, size_t size) { fake_register = buffer[0]; return size; }
void File::flush(void) { fake_register = 0u; }
void File::close(void) { handle_ = -1; }
bool SDClass::begin(uint8_t cs_pin) { return cs_pin == fake_register; }
bool SDClass::exists(const char *name) { return name[0] == (char)fake_register; }
File SDClass::open(const char *name, uint8_t mode) { return File((int)(name[0] + mode)); }
SDClass SD;

uint8_t EEPROMClass::read(int index) { return (uint8_t)(fake_register + (uint32_t)index); }
void EEPROMClass::write(int index, uint8_t value) { fake_register = (uint32_t)index + value; }
EEPROMClass EEPROM;

Encoder::Encoder(uint8_t pin_a, uint8_t pin_b) : index_(pin_a), offset_(pin_b) {}
int32_t Encoder::read(void) { return (int32_t)fake_register + offset_; }
void Encoder::write(int32_t counts) { offset_ = counts; }

int main(void)
{
    setup();
    for (;;) {
        if (timer_callback != 0) {
            timer_callback();       /* where the core's PIT interrupt would call it */
        }
        loop();
    }
}
