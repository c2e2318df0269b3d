/* Stand-in for Teensyduino's IntervalTimer (tests only, README.md). */
#ifndef TVCFDI_STANDIN_INTERVALTIMER_H
#define TVCFDI_STANDIN_INTERVALTIMER_H

#include <stdint.h>

class IntervalTimer {
public:
    bool begin(void (*funct)(), unsigned int microseconds);
    void end(void);
};

#endif
