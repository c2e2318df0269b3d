/* Minimal stand-in for Teensyduino's IntervalTimer (declarations only). */
#ifndef TVCFDI_STUB_INTERVALTIMER_H
#define TVCFDI_STUB_INTERVALTIMER_H

#include <stdint.h>

class IntervalTimer {
public:
    bool begin(void (*funct)(), unsigned int microseconds);
    void end();
};

#endif
