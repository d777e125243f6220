/* Instruction counting on QEMU without a cycle counter.
 *
 * QEMU models no DWT->CYCCNT and no pipeline; but with `-icount shift=0` the
 * virtual clock advances exactly 1 ns per executed guest instruction.  SysTick
 * (CLKSOURCE = processor clock, 25 MHz on mps2-an386) is driven by that virtual
 * clock, so one SysTick tick == 40 instructions.  icount_calibrate() measures
 * this ratio with a loop of known instruction count instead of assuming it.
 * On real hardware the same code measures core cycles (ratio 1). */
#ifndef ICOUNT_H
#define ICOUNT_H

#include <stdint.h>

void icount_init(void);                 /* SysTick free-running, 24 bit, no IRQ */
uint32_t icount_now(void);              /* raw SysTick value (counts down) */
/* ticks between two icount_now() readings (< 2^24 ticks apart) */
static inline uint32_t icount_ticks(uint32_t start, uint32_t end)
{
    return (start - end) & 0x00FFFFFFu;
}
/* Instructions per tick, from two runs of a 2-instruction asm loop. */
float icount_calibrate(void);

#endif
