"""Layer 3, C: rendering of a design through ``templates/`` (float32, q31,
the on-target parameter update, the frame layer) and building it (gcc, the
Cortex-M7 object). Imports the layers below only."""
