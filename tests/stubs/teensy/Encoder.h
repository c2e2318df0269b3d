/* Stand-in for the Encoder library bundled with Teensyduino (tests only,
 * README.md): a quadrature encoder on two pins, read() in counts. */
#ifndef TVCFDI_STANDIN_ENCODER_H
#define TVCFDI_STANDIN_ENCODER_H

#include <stdint.h>

class Encoder {
public:
    Encoder(uint8_t pin_a, uint8_t pin_b);
    int32_t read(void);
    void write(int32_t counts);
private:
    int index_;
    int32_t offset_;
};

#endif
