/* Linker script for QEMU's mps2-an500 (Cortex-M7): code in ZBT SSRAM1 at
 * 0x00000000 (the vector table at reset, VTOR = 0), data and stack in ZBT
 * SSRAM2/3 at 0x20000000. docs/target.md */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(reset_handler)
_stack_size = 0x4000;

SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > CODE

    .ARM.exidx : { *(.ARM.exidx*) } > CODE

    _data_load = LOADADDR(.data);
    .data : {
        _data_start = .;
        *(.data*)
        . = ALIGN(4);
        _data_end = .;
    } > RAM AT > CODE

    .bss (NOLOAD) : {
        _bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        _bss_end = .;
    } > RAM

    .stack (NOLOAD) : {
        . = ALIGN(8);
        . = . + _stack_size;
        _stack_top = .;
    } > RAM
}
