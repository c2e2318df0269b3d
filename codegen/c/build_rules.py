"""What a build of generated C is held to: the compiler flags (one definition
for the generated Makefile, the pipeline's builds, the frame-node builds and
the Cortex-M7 emulator) and the accuracy limit of its arithmetic.

``-ffp-contract=off`` is in every flag set that is compared bit for bit
with the Python references: a fused multiply-add would round once where the
reference rounds twice.
"""

#: compiler flags by use
FLAGS = {
    "strict": ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"],
    "host": ["-O2", "-ffp-contract=off"],
    "m7": ["-O2", "-ffp-contract=off", "-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard",
           "-mthumb", "-ffunction-sections", "-fdata-sections"],
    "sanitize": ["-O1", "-g", "-ffp-contract=off", "-fsanitize=address,undefined",
                 "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"],
}

#: largest float32 (or q31) vs float64 residual difference allowed, as a fraction of
#: the residual's threshold: above it the threshold is too small for the arithmetic
ACCURACY_LIMIT = 0.01
