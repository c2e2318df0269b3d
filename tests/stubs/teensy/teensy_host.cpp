/* Host stand-in of the Teensyduino core (tests only, README.md): runs a
 * sketch in simulated time. The IntervalTimer callback fires every period
 * (row k of the stimulus on the k-th call), loop() runs once after each, the
 * ports get their scripted bytes on time, USB serial is a file descriptor,
 * the SD card a directory. With --realtime, simulated time follows the wall
 * clock (a live USB link, e.g. the monitor). */
#define _POSIX_C_SOURCE 200809L
#include <Arduino.h>
#include <EEPROM.h>
#include <Encoder.h>
#include <IntervalTimer.h>
#include <SD.h>

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

namespace {

uint64_t now_us = 0;
void (*timer_cb)(void) = nullptr;
uint32_t timer_period = 0;
uint64_t ticks = 0;
int interrupts_off = 0;

struct Stimulus {
    int32_t n_analog = 0, n_encoders = 0, n_digital = 0, n_rows = 0;
    int32_t *analog_pins = nullptr, *digital_pins = nullptr, *rows = nullptr;
    int32_t value(uint64_t row, int32_t column) const {
        if (n_rows == 0) {
            return 0;
        }
        const uint64_t r = row < (uint64_t)n_rows ? row : (uint64_t)n_rows - 1u;
        return rows[r * (uint64_t)(n_analog + n_encoders + n_digital) + (uint64_t)column];
    }
} stim;
int encoders_made = 0;

/* a port: received bytes waiting, a script of timed input, an output fd */
struct Port {
    uint8_t rx[1 << 16];
    size_t head = 0, tail = 0;
    FILE *script = nullptr;
    uint64_t next_t = 0;
    char next_text[512];
    bool have_next = false;
    int out_fd = -1;
    int in_fd = -1;          /* USB: bytes from a descriptor */
    void push(const uint8_t *p, size_t n) {
        for (size_t k = 0; k < n && head - tail < sizeof rx; ++k) {
            rx[head++ % sizeof rx] = p[k];
        }
    }
    void load_next(void) {
        char line[600];
        have_next = false;
        while (script && fgets(line, sizeof line, script)) {
            char *end;
            unsigned long long t = strtoull(line, &end, 10);
            if (end == line) {
                continue;
            }
            while (*end == ' ') {
                ++end;
            }
            size_t n = strcspn(end, "\n");
            if (n >= sizeof next_text - 2) {
                n = sizeof next_text - 2;
            }
            memcpy(next_text, end, n);
            next_text[n] = '\n';
            next_text[n + 1] = '\0';
            next_t = t;
            have_next = true;
            return;
        }
    }
    void deliver(uint64_t t) {
        while (have_next && next_t <= t) {
            push((const uint8_t *)next_text, strlen(next_text));
            load_next();
        }
        if (in_fd >= 0) {
            uint8_t buf[4096];
            ssize_t n = ::read(in_fd, buf, sizeof buf);
            if (n > 0) {
                push(buf, (size_t)n);
            }
        }
    }
} ports[3];

const char *sd_dir = ".";
FILE *files[8];

Port &port_of(int index) { return ports[index >= 0 && index < 3 ? index : 0]; }

int32_t *read_ints(FILE *f, int32_t n)
{
    int32_t *p = (int32_t *)calloc((size_t)(n > 0 ? n : 1), sizeof(int32_t));
    if (n > 0 && fread(p, sizeof(int32_t), (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "stimulus: truncated\n");
        exit(2);
    }
    return p;
}

void load_stimulus(const char *path)
{
    FILE *f = fopen(path, "rb");
    int32_t head[5];
    if (!f || fread(head, sizeof head, 1, f) != 1 || head[0] != 0x31545354) {
        fprintf(stderr, "stimulus %s: not a TST1 file\n", path);
        exit(2);
    }
    stim.n_analog = head[1];
    stim.n_encoders = head[2];
    stim.n_digital = head[3];
    stim.n_rows = head[4];
    stim.analog_pins = read_ints(f, stim.n_analog);
    stim.digital_pins = read_ints(f, stim.n_digital);
    stim.rows = read_ints(f, stim.n_rows * (stim.n_analog + stim.n_encoders + stim.n_digital));
    fclose(f);
}

uint64_t wall_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

}  // namespace

extern "C" {
int analogRead(uint8_t pin)
{
    for (int32_t k = 0; k < stim.n_analog; ++k) {
        if (stim.analog_pins[k] == pin) {
            return stim.value(ticks, k);
        }
    }
    return 0;
}
void analogReadResolution(unsigned int bits) { (void)bits; }
int digitalRead(uint8_t pin)
{
    for (int32_t k = 0; k < stim.n_digital; ++k) {
        if (stim.digital_pins[k] == pin) {
            return stim.value(ticks, stim.n_analog + stim.n_encoders + k);
        }
    }
    return HIGH;
}
void pinMode(uint8_t pin, uint8_t mode) { (void)pin; (void)mode; }
uint32_t micros(void) { return (uint32_t)now_us; }
uint32_t millis(void) { return (uint32_t)(now_us / 1000u); }
void delay(uint32_t ms) { now_us += (uint64_t)ms * 1000u; }
void noInterrupts(void) { ++interrupts_off; }
void interrupts(void) { --interrupts_off; }
}

void HardwareSerial::begin(uint32_t baud) { (void)baud; }
int HardwareSerial::available(void)
{
    Port &p = port_of(port_);
    if (p.head == p.tail) {
        p.deliver(now_us);
    }
    return (int)(p.head - p.tail);
}
int HardwareSerial::read(void)
{
    Port &p = port_of(port_);
    if (p.head == p.tail) {
        return -1;
    }
    return p.rx[p.tail++ % sizeof p.rx];
}
int HardwareSerial::availableForWrite(void) { return 4096; }
size_t HardwareSerial::write(uint8_t byte) { return write(&byte, 1u); }
size_t HardwareSerial::write(const uint8_t *buffer, size_t size)
{
    Port &p = port_of(port_);
    size_t off = 0;
    while (p.out_fd >= 0 && off < size) {
        ssize_t n = ::write(p.out_fd, buffer + off, size - off);
        if (n <= 0) {
            if (n < 0 && errno == EAGAIN) {
                continue;
            }
            p.out_fd = -1;
            break;
        }
        off += (size_t)n;
    }
    return size;
}
void HardwareSerial::print(const char *s) { write((const uint8_t *)s, strlen(s)); }
void HardwareSerial::println(const char *s) { print(s); write((const uint8_t *)"\r\n", 2u); }

usb_serial_class Serial;
HardwareSerial Serial1(1);
HardwareSerial Serial2(2);

bool IntervalTimer::begin(void (*funct)(), unsigned int microseconds)
{
    timer_cb = funct;
    timer_period = microseconds;
    return true;
}
void IntervalTimer::end(void) { timer_cb = nullptr; }

size_t File::write(const uint8_t *buffer, size_t size)
{
    if (handle_ < 0 || !files[handle_]) {
        return 0;
    }
    return fwrite(buffer, 1, size, files[handle_]);
}
void File::flush(void)
{
    if (handle_ >= 0 && files[handle_]) {
        fflush(files[handle_]);
    }
}
void File::close(void)
{
    if (handle_ >= 0 && files[handle_]) {
        fclose(files[handle_]);
        files[handle_] = nullptr;
    }
    handle_ = -1;
}
bool SDClass::begin(uint8_t cs_pin) { return cs_pin == BUILTIN_SDCARD; }
bool SDClass::exists(const char *name)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", sd_dir, name);
    return access(path, F_OK) == 0;
}
File SDClass::open(const char *name, uint8_t mode)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", sd_dir, name);
    for (int k = 0; k < 8; ++k) {
        if (!files[k]) {
            files[k] = fopen(path, mode == FILE_WRITE ? "ab" : "rb");
            return files[k] ? File(k) : File();
        }
    }
    return File();
}
SDClass SD;

static uint8_t eeprom[4284];
uint8_t EEPROMClass::read(int index) { return (index >= 0 && index < 4284) ? eeprom[index] : 0u; }
void EEPROMClass::write(int index, uint8_t value)
{
    if (index >= 0 && index < 4284) {
        eeprom[index] = value;
    }
}
EEPROMClass EEPROM;

Encoder::Encoder(uint8_t pin_a, uint8_t pin_b) : index_(encoders_made++), offset_(0) { (void)pin_a; (void)pin_b; }
int32_t Encoder::read(void) { return stim.value(ticks, stim.n_analog + index_) + offset_; }
void Encoder::write(int32_t counts) { offset_ = counts - stim.value(ticks, stim.n_analog + index_); }

static FILE *open_script(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "cannot open %s\n", path);
        exit(2);
    }
    return f;
}

int main(int argc, char **argv)
{
    double seconds = 1.0;
    bool realtime = false;
    for (int k = 1; k + 1 < argc || (k < argc && strcmp(argv[k], "--realtime") == 0); ++k) {
        const char *a = argv[k];
        if (strcmp(a, "--realtime") == 0) {
            realtime = true;
        } else if (strcmp(a, "--seconds") == 0) {
            seconds = atof(argv[++k]);
        } else if (strcmp(a, "--stimulus") == 0) {
            load_stimulus(argv[++k]);
        } else if (strcmp(a, "--sd") == 0) {
            sd_dir = argv[++k];
        } else if (strcmp(a, "--fault-in") == 0) {
            ports[1].script = open_script(argv[++k]);
        } else if (strcmp(a, "--fault-out") == 0) {
            ports[1].out_fd = ::open(argv[++k], O_WRONLY | O_CREAT | O_TRUNC, 0600);
        } else if (strcmp(a, "--imu-in") == 0) {
            ports[2].script = open_script(argv[++k]);
        } else if (strcmp(a, "--usb") == 0) {
            int fd = ::open(argv[++k], O_RDWR | O_NOCTTY | O_NONBLOCK);
            if (fd < 0) {
                fprintf(stderr, "cannot open %s\n", argv[k]);
                return 2;
            }
            ports[0].in_fd = fd;
            ports[0].out_fd = fd;
        } else {
            fprintf(stderr, "unknown option %s\n", a);
            return 2;
        }
    }
    for (Port &p : ports) {
        p.load_next();
    }
    setup();
    if (!timer_cb || timer_period == 0) {
        fprintf(stderr, "the sketch started no IntervalTimer\n");
        return 1;
    }
    const uint64_t end = (uint64_t)(seconds * 1e6);
    const uint64_t start = wall_us();
    while (now_us + timer_period <= end) {
        now_us += timer_period;
        if (realtime) {
            while (wall_us() - start < now_us) {
                struct timespec ts = {0, 100000};
                nanosleep(&ts, nullptr);
            }
        }
        for (Port &p : ports) {
            p.deliver(now_us);
        }
        timer_cb();
        ++ticks;
        loop();
        if (interrupts_off != 0) {
            fprintf(stderr, "noInterrupts() without interrupts() at t = %llu us\n", (unsigned long long)now_us);
            return 1;
        }
    }
    for (FILE *&f : files) {
        if (f) {
            fclose(f);
            f = nullptr;
        }
    }
    return 0;
}
