#include <string.h>
#include "semihost.h"

#define SYS_OPEN          0x01
#define SYS_CLOSE         0x02
#define SYS_WRITE         0x05
#define SYS_READ          0x06
#define SYS_WRITE0        0x04
#define SYS_EXIT          0x18
#define SYS_EXIT_EXTENDED 0x20
#define ADP_Stopped_ApplicationExit 0x20026u

static int sh_call(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static char buf[128];
static unsigned len;

void sh_flush(void)
{
    if (len) {
        buf[len] = '\0';
        sh_call(SYS_WRITE0, buf);
        len = 0;
    }
}

void sh_putc(char c)
{
    buf[len++] = c;
    if (c == '\n' || len == sizeof buf - 1)
        sh_flush();
}

void sh_puts(const char *s)
{
    while (*s)
        sh_putc(*s++);
}

void sh_put_uint(unsigned long v)
{
    char tmp[12];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n)
        sh_putc(tmp[--n]);
}

void sh_put_int(long v)
{
    if (v < 0) {
        sh_putc('-');
        sh_put_uint(0ul - (unsigned long)v);
    } else {
        sh_put_uint((unsigned long)v);
    }
}

void sh_put_hex(uint32_t v)
{
    int i;
    sh_puts("0x");
    for (i = 28; i >= 0; i -= 4)
        sh_putc("0123456789abcdef"[(v >> i) & 0xFu]);
}

/* Diagnostics only: decimal scaling by repeated *10 / /10 is inexact in the
 * last digit or so; print the hex bits as well when exactness matters. */
void sh_put_float(float v, int sig)
{
    int e = 0, i;
    unsigned long digits;
    unsigned long scale = 1;
    if (v != v) { sh_puts("nan"); return; }
    if (v < 0.0f) { sh_putc('-'); v = -v; }
    if (v > 3.4028235e38f) { sh_puts("inf"); return; }
    if (sig < 1) sig = 1;
    if (sig > 9) sig = 9;
    for (i = 1; i < sig; i++) scale *= 10u;
    if (v != 0.0f) {
        while (v >= 10.0f) { v /= 10.0f; e++; }
        while (v < 1.0f) { v *= 10.0f; e--; }
    }
    digits = (unsigned long)(v * (float)scale + 0.5f);
    if (digits >= scale * 10u) { digits /= 10u; e++; }
    {
        char tmp[10];
        int n;
        for (n = 0; n < sig; n++) { tmp[sig - 1 - n] = (char)('0' + digits % 10u); digits /= 10u; }
        sh_putc(tmp[0]);
        if (sig > 1) {
            sh_putc('.');
            for (n = 1; n < sig; n++) sh_putc(tmp[n]);
        }
    }
    sh_putc('e');
    sh_putc(e < 0 ? '-' : '+');
    if (e < 0) e = -e;
    if (e < 10) sh_putc('0');
    sh_put_uint((unsigned long)e);
}

void sh_put_fixed(float v, int decimals)
{
    unsigned long ip, fp, scale = 1;
    int i;
    if (v < 0.0f) { sh_putc('-'); v = -v; }
    for (i = 0; i < decimals; i++) scale *= 10u;
    ip = (unsigned long)v;
    fp = (unsigned long)((v - (float)ip) * (float)scale + 0.5f);
    if (fp >= scale) { ip++; fp -= scale; }
    sh_put_uint(ip);
    if (decimals > 0) {
        char tmp[10];
        sh_putc('.');
        for (i = decimals - 1; i >= 0; i--) { tmp[i] = (char)('0' + fp % 10u); fp /= 10u; }
        for (i = 0; i < decimals; i++) sh_putc(tmp[i]);
    }
}

/* ---- host files (SYS_OPEN / SYS_READ / SYS_WRITE / SYS_CLOSE) ---- */
int sh_open(const char *path, int mode)
{
    volatile uint32_t block[3];
    block[0] = (uint32_t)path;
    block[1] = (uint32_t)mode;
    block[2] = (uint32_t)strlen(path);
    return sh_call(SYS_OPEN, (void *)block);
}

int sh_close(int fd)
{
    volatile uint32_t block[1];
    block[0] = (uint32_t)fd;
    return sh_call(SYS_CLOSE, (void *)block);
}

/* SYS_READ returns the number of bytes NOT read: loop until all n arrived (a pipe may
 * deliver less); -1 at end of file or on an error. */
int sh_read_all(int fd, void *buf, unsigned n)
{
    volatile uint32_t block[3];
    unsigned char *p = (unsigned char *)buf;
    while (n) {
        int left;
        block[0] = (uint32_t)fd;
        block[1] = (uint32_t)p;
        block[2] = n;
        left = sh_call(SYS_READ, (void *)block);
        if (left < 0 || (unsigned)left >= n)
            return -1;
        p += n - (unsigned)left;
        n = (unsigned)left;
    }
    return 0;
}

int sh_write_all(int fd, const void *buf, unsigned n)
{
    volatile uint32_t block[3];
    block[0] = (uint32_t)fd;
    block[1] = (uint32_t)buf;
    block[2] = n;
    return sh_call(SYS_WRITE, (void *)block) == 0 ? 0 : -1;
}

void sh_exit(int code)
{
    /* Parameter block {reason, subcode}: QEMU exits with `subcode`.
     * (Plain SYS_EXIT on 32-bit ARM can only signal 0 = ApplicationExit or 1.) */
    static volatile uint32_t block[2];
    sh_flush();
    block[0] = ADP_Stopped_ApplicationExit;
    block[1] = (uint32_t)code;
    sh_call(SYS_EXIT_EXTENDED, (void *)block);
    /* Fallback for hosts without SYS_EXIT_EXTENDED */
    sh_call(SYS_EXIT, (void *)(code == 0 ? ADP_Stopped_ApplicationExit : 0x20024u));
    for (;;) { }
}
