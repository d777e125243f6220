/* Startup for the QEMU mps2-an386 (Cortex-M4F) bare-metal test firmware.
 *
 * Reset_Handler: enable the FPU (CPACR CP10/CP11 full access) *before* any
 * C code that might touch an FP register, copy .data from flash, zero .bss,
 * call main() and report its return value through semihosting SYS_EXIT_EXTENDED,
 * so qemu-system-arm exits with main()'s return code.
 * Fault handlers print the stacked PC/LR and the fault status registers and
 * exit with status 3 (HardFault), 4 (MemManage), 5 (BusFault), 6 (UsageFault),
 * 7 (other). */
#include <stdint.h>
#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void) __attribute__((naked, noreturn));
void reset_c(void) __attribute__((noreturn, used));
void fault_c(uint32_t *frame, uint32_t exc_return, uint32_t ipsr) __attribute__((noreturn, used));
void Fault_Handler(void) __attribute__((naked));

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define SCB_CFSR  (*(volatile uint32_t *)0xE000ED28u)
#define SCB_HFSR  (*(volatile uint32_t *)0xE000ED2Cu)
#define SCB_MMFAR (*(volatile uint32_t *)0xE000ED34u)
#define SCB_BFAR  (*(volatile uint32_t *)0xE000ED38u)
#define SCB_SHCSR (*(volatile uint32_t *)0xE000ED24u)

void Reset_Handler(void)
{
    /* Pure assembly so that no compiler-generated FP instruction can run
     * before CP10/CP11 are enabled (they would UsageFault/NOCP). */
    __asm__ volatile(
        "ldr r0, =0xE000ED88 \n"  /* CPACR */
        "ldr r1, [r0]        \n"
        "orr r1, r1, #(0xF << 20) \n"
        "str r1, [r0]        \n"
        "dsb                 \n"
        "isb                 \n"
        "ldr r0, =_estack    \n"
        "mov sp, r0          \n"
        "b reset_c           \n"
        ".ltorg              \n");
}

void reset_c(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    int rc;
    while (dst < &_edata)
        *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;)
        *dst++ = 0u;
    /* enable MemManage/BusFault/UsageFault so they are reported separately */
    SCB_SHCSR |= (7u << 16);
    rc = main();
    sh_exit(rc);
}

void Fault_Handler(void)
{
    __asm__ volatile(
        "tst lr, #4      \n"
        "ite eq          \n"
        "mrseq r0, msp   \n"
        "mrsne r0, psp   \n"
        "mov r1, lr      \n"
        "mrs r2, ipsr    \n"
        "b fault_c       \n");
}

void fault_c(uint32_t *frame, uint32_t exc_return, uint32_t ipsr)
{
    static const char *const names[] = {"?", "?", "NMI", "HardFault", "MemManage", "BusFault", "UsageFault"};
    uint32_t exc = ipsr & 0x1FFu;
    sh_puts("\n*** FAULT: ");
    sh_puts(exc < 7u ? names[exc] : "exception");
    sh_puts(" ipsr=");   sh_put_uint(exc);
    sh_puts(" pc=");     sh_put_hex(frame[6]);
    sh_puts(" lr=");     sh_put_hex(frame[5]);
    sh_puts(" exc_return="); sh_put_hex(exc_return);
    sh_puts("\n    cfsr="); sh_put_hex(SCB_CFSR);
    sh_puts(" hfsr="); sh_put_hex(SCB_HFSR);
    sh_puts(" mmfar="); sh_put_hex(SCB_MMFAR);
    sh_puts(" bfar="); sh_put_hex(SCB_BFAR);
    sh_puts("\n");
    sh_exit(exc >= 3u && exc <= 6u ? (int)exc : 7);
}

/* Cortex-M4 core exceptions and the first 32 AN386 IRQs.  No interrupt is
 * enabled; anything unexpected is reported by Fault_Handler (exit 7).
 * A struct keeps the initial SP an object pointer (ISO C forbids converting it
 * to a function pointer). */
#define H Fault_Handler
struct vector_table {
    uint32_t *initial_sp;
    void (*handler[15 + 32])(void);
};
__attribute__((section(".isr_vector"), used))
const struct vector_table vector_table = {
    &_estack,
    {
        Reset_Handler,
        H, /* NMI */        H, /* HardFault */ H, /* MemManage */
        H, /* BusFault */   H, /* UsageFault */
        0, 0, 0, 0,
        H, /* SVCall */     H, /* DebugMon */  0,
        H, /* PendSV */     H, /* SysTick */
        H, H, H, H, H, H, H, H, H, H, H, H, H, H, H, H,
        H, H, H, H, H, H, H, H, H, H, H, H, H, H, H, H,
    },
};
#undef H
