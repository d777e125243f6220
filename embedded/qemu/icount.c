#include "icount.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

void icount_init(void)
{
    SYST_CSR = 0u;
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0u;        /* any write clears; reload on next tick */
    SYST_CSR = 5u;        /* ENABLE | CLKSOURCE = processor clock, TICKINT = 0 */
}

uint32_t icount_now(void)
{
    return SYST_CVR;
}

/* exactly 2*n instructions in the loop body (subs + bne) */
static uint32_t spin_ticks(uint32_t n)
{
    uint32_t t0, t1;
    t0 = icount_now();
    __asm__ volatile(
        "1: subs %0, %0, #1 \n"
        "   bne 1b          \n"
        : "+r"(n) : : "cc");
    t1 = icount_now();
    return icount_ticks(t0, t1);
}

float icount_calibrate(void)
{
    const uint32_t n1 = 10000u, n2 = 210000u;
    uint32_t a = spin_ticks(n1);
    uint32_t b = spin_ticks(n2);
    if (b <= a)
        return 0.0f;
    return (float)(2u * (n2 - n1)) / (float)(b - a);
}
