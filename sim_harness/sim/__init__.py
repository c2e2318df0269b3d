"""The bench twin: plant physics (and its C kernel), sensors, faults and
scenarios, excitation profiles, disturbances, the Teensy-side measurement
chain, the log format. Never imports :mod:`codegen`."""
