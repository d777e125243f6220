/* Host stand-ins for qemu/semihost.c and qemu/icount.c, so that qemu/wip_main.c
 * also runs on the host (under -fsanitize=address,undefined and valgrind).
 * icount_calibrate() returns 0: wip_main.c prints no instruction counts on the host. */
#include <stdio.h>
#include <stdlib.h>
#include "semihost.h"
#include "icount.h"

void sh_puts(const char *s) { fputs(s, stdout); }
void sh_putc(char c) { putchar(c); }
void sh_flush(void) { fflush(stdout); }
void sh_put_int(long v) { printf("%ld", v); }
void sh_put_uint(unsigned long v) { printf("%lu", v); }
void sh_put_hex(uint32_t v) { printf("0x%08lx", (unsigned long)v); }
void sh_put_float(float v, int sig) { printf("%.*e", sig > 1 ? sig - 1 : 0, (double)v); }
void sh_put_fixed(float v, int decimals) { printf("%.*f", decimals, (double)v); }
void sh_exit(int code) { fflush(stdout); exit(code); }
void icount_init(void) {}
uint32_t icount_now(void) { return 0u; }
float icount_calibrate(void) { return 0.0f; }
