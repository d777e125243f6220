/* Linker script for QEMU mps2-an386 (Cortex-M4F), sized like a mid-range MCU.
 *
 * QEMU's AN385/AN386 memory map (hw/arm/mps2.c):
 *   0x00000000-0x003FFFFF  ZBT SSRAM1 (4 MiB; the "code" memory the FPGA boots
 *                          from; VTOR resets to 0, so the vector table goes here)
 *   0x20000000-0x203FFFFF  ZBT SSRAM2/3 (4 MiB; data SRAM)
 *   0x21000000-0x21FFFFFF  PSRAM (16 MiB)
 *   0x40000000-            APB peripherals (CMSDK timers, UARTs, ...)
 * QEMU loads the ELF's load addresses (-kernel), then the core fetches SP and
 * PC from address 0.  We only *use* 512 KiB at 0x0 ("flash", read-only by
 * convention) and 128 KiB at 0x20000000 ("RAM"), so overflowing either is a
 * link error here exactly as on a real part. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 512K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

_stack_size = 8K;      /* main stack (MSP) */
_heap_size  = 0;       /* no heap: nothing may call malloc (no _sbrk is provided) */

ENTRY(Reset_Handler)

SECTIONS
{
    .isr_vector : ALIGN(512)
    {
        KEEP(*(.isr_vector))
    } > FLASH

    .text :
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        KEEP(*(.init)) KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH

    _sidata = LOADADDR(.data);
    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    .heap (NOLOAD) : ALIGN(8)
    {
        __heap_start = .;
        . += _heap_size;
        __heap_end = .;
    } > RAM

    /* the stack is the top _stack_size bytes of RAM, growing down */
    _estack = ORIGIN(RAM) + LENGTH(RAM);
    _sstack = _estack - _stack_size;

    ASSERT(__heap_end <= _sstack, "RAM overflow: .data + .bss collide with the stack")
}
